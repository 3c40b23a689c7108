// A trained checkpoint behind the evaluation Policy seam: environment observations in, actions
// in the environment's units out, with exactly the preprocessing the training loader applied
// (data/loader.h) and the normalisation statistics saved with the checkpoint
// (train/checkpoint.h PolicyProcessor).
//
//   eval::Observation -> one-sample Batch -> fibertune::PolicyModel::sample_actions -> [H, action_dim]
//
// Cameras. Each processor camera slot names the dataset key that filled it in training; the
// recorder (sim/recorder.h) stores the simulator camera "front" as observation.images.front, so
// the slot takes the observation image whose name is the key without the
// "observation.images." prefix (a key without that prefix is matched as is). An empty key or
// an image the observation lacks gives an empty slot (all -1, mask false), as the loader does
// for a key the dataset lacks. Images go through pi05_image_preprocess, the loader's own
// resize-with-pad and [-1, 1] mapping, without the training-only augmentation.
//
// State: normalised with the processor's statistics and mode, then zero-padded to the policy's
// max_state_dim. Actions: the first action_dim columns of the policy's chunk, unnormalised.
//
// Sampling noise comes from a CPU generator seeded with sample_seed(episode seed, call index),
// so an episode's actions are a pure function of its seed and observations: paired evaluation
// trials stay paired, and a rerun reproduces them.
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "eval/env.h"
#include "eval/policy.h"
#include "nn/batch.h"
#include "train/checkpoint.h"

namespace fibertune::eval {

// The dataset-key prefix of camera images (LeRobot's and the recorder's convention).
inline constexpr std::string_view kImageKeyPrefix = "observation.images.";

// The observation camera name a processor camera key refers to: "observation.images.front" ->
// "front"; a key without the prefix is returned unchanged; an empty key stays empty.
std::string observation_camera_name(const std::string& dataset_key);

// The seed of the sampling generator for call `call` (0, 1, ... within an episode) of the
// episode seeded `episode_seed`.
uint64_t sample_seed(uint64_t episode_seed, int64_t call);

// The widths the policy takes (pad targets) and its chunk length.
struct BatchShape {
  int64_t max_state_dim = 32;
  int64_t max_action_dim = 32;
  int64_t horizon = 50;
};

// The one-sample Batch (CPU) the training loader would have built for `obs` under `processor`:
// images [1, C, 3, S, S], image_masks [1, C], camera_names, tasks {obs.task}, state [1, Ds_max];
// actions [1, H, Da_max] zeros with action_is_pad false (sampling ignores them); frame_indices
// {obs.step}. Throws fibertune::Error when obs.state has another width than
// processor.state_dim, an image's pixel buffer does not match its size, every camera slot ends
// up empty (no image matches any processor key), or the statistics do not fit.
Batch observation_batch(const eval::Observation& obs, const PolicyProcessor& processor, const BatchShape& shape);

struct ModelPolicyOptions {
  // "cpu", "cuda", "cuda:1", ... (LibTorch's device syntax).
  std::string device = "cpu";
  // "float32" or "bfloat16"; empty: the precision the checkpoint was trained in.
  std::string dtype;
  // A LeRobot policy folder's dataset statistics, and a tokenizer replacing the processor's
  // (train/policy_source.h).
  std::filesystem::path stats;
  std::filesystem::path tokenizer;
};

class ModelPolicy : public Policy {
 public:
  // Loads the policy `path` names (a run directory, its checkpoints/, a step directory or a
  // step's pretrained_model/, a policy folder, or a LeRobot policy folder with options.stats;
  // train/policy_source.h): its processor, then the policy weights
  // through make_policy, on options.device. Throws fibertune::Error for a path without a
  // complete checkpoint, weights that do not fit the processor's architecture, a processor whose
  // image size or camera count the policy cannot take, or a device this LibTorch lacks.
  explicit ModelPolicy(const std::filesystem::path& path, const ModelPolicyOptions& options = {});
  ~ModelPolicy() override;

  // The resolved checkpoint step directory.
  std::string name() const override { return dir_.string(); }
  // Restarts the call counter under the episode's seed.
  void reset(uint64_t episode_seed) override;
  // [horizon, action_dim] float32 (CPU) in the environment's units. Throws fibertune::Error as
  // observation_batch does.
  torch::Tensor sample_actions(const eval::Observation& obs) override;
  bool needs_images() const override { return true; }
  // One chunk for each observation, sampled together with one generator seeded `seed`:
  // [B, horizon, action_dim] float32 (CPU) in the environment's units. For one observation it
  // is sample_actions' chunk under the same seed, bit for bit; in a batch each sample's noise
  // depends on its position. Throws fibertune::Error as observation_batch does.
  torch::Tensor sample_batch(const std::vector<const eval::Observation*>& observations, uint64_t seed);

  // What sample_actions feeds the policy for `obs` (on the CPU).
  Batch make_batch(const eval::Observation& obs) const;
  const PolicyProcessor& processor() const { return processor_; }
  fibertune::PolicyModel& policy() { return *policy_; }
  int64_t horizon() const { return shape_.horizon; }

 private:
  std::filesystem::path dir_;
  PolicyProcessor processor_;
  std::unique_ptr<fibertune::PolicyModel> policy_;
  BatchShape shape_;
  torch::Device device_;
  uint64_t episode_seed_ = 0;
  int64_t calls_ = 0;
  bool warned_missing_ = false;
};

}  // namespace fibertune::eval
