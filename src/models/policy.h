// PolicyModel, the model side of the Policy seam (DESIGN.md): what the trainer, the evaluator
// and the server need from a VLA network, whatever its architecture (eval::Policy is the
// environment side: observations in, actions in the environment's units out). It consumes the loader's Batch (images in [-1, 1] with camera
// masks, task text, normalised and padded state and actions) and works in normalised action
// units; normalisation statistics live with the checkpoint (train/checkpoint.h), not here.
//
//   forward_train(batch, hook, generator) -> {task loss, hooked visual tokens [B, T, d]}
//   sample_actions(batch, generator)      -> [B, horizon, max_action_dim] (normalised units)
//
// The hook names a prefix layer and a camera slot; the policy returns that layer's image-token
// hidden states from the same forward pass that computes the task loss (no second pass), with
// their autograd graph, for the FiberTune objective.
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "models/policy_options.h"
#include "nn/batch.h"

namespace fibertune {

struct PolicyHook {
  bool enabled = true;
  int64_t layer = -1;  // -1: the architecture's default (pi0.5: hidden_states[8]; see pi05.h)
  int64_t camera = 0;  // camera slot whose image tokens are returned
};

struct PolicyTrainOutput {
  torch::Tensor task_loss;  // scalar float32
  torch::Tensor hooked;     // [B, T, d] (undefined when the hook is off)
};

class PolicyModel {
 public:
  virtual ~PolicyModel() = default;

  virtual std::string architecture() const = 0;  // "pi05"
  virtual std::string config_name() const = 0;   // "pi05-tiny"
  // The LibTorch module holding every parameter (for the optimiser, devices, DDP).
  virtual torch::nn::Module& module() = 0;
  // Parameters that train under the freeze options, with their checkpoint names.
  virtual std::vector<std::pair<std::string, torch::Tensor>> trainable_parameters() = 0;

  // The training pass on `batch` (already on the policy's device); the flow noise and time are
  // drawn from `generator` (CPU), so a seed fixes them. Throws fibertune::Error on a batch the
  // policy cannot take (wrong image size, too many cameras, widths above the policy's).
  virtual PolicyTrainOutput forward_train(const Batch& batch, const PolicyHook& hook, at::Generator& generator) = 0;
  // Actions for the observation parts of `batch` (images, masks, tasks, state; actions are
  // ignored): [B, horizon, max_action_dim] float32 in normalised units, deterministic for a
  // fixed generator state. Runs without grad and in eval mode.
  virtual torch::Tensor sample_actions(const Batch& batch, at::Generator& generator) = 0;

  // What the data pipeline must produce for this policy.
  virtual int64_t image_size() const = 0;   // S of [B, C, 3, S, S]
  virtual int64_t max_cameras() const = 0;  // camera slots it was built for
  virtual int64_t horizon() const = 0;      // action chunk length H
  virtual int64_t max_action_dim() const = 0;
  virtual int64_t max_state_dim() const = 0;
  // The hooked tokens' shape for `hook`: T (a square grid's token count) and d.
  virtual std::pair<int64_t, int64_t> hook_shape(const PolicyHook& hook) const = 0;

  // Writes the policy in its checkpoint format (pi0.5: LeRobot's model.safetensors +
  // config.json with the original names) into `dir`, atomically. `dtype` kFloat or kBFloat16
  // converts every tensor; std::nullopt keeps each tensor's own dtype (bit-exact resume of a
  // mixed-precision model).
  virtual void save_pretrained(const std::filesystem::path& dir,
                               std::optional<torch::ScalarType> dtype = std::nullopt) = 0;

  virtual torch::Device device() const = 0;
  virtual void to(const torch::Device& device) = 0;
};

// A policy of options.name, initialised from options.pretrained or at random from init_seed,
// with precision, freezing and checkpointing applied, on the CPU. Random initialisation seeds
// LibTorch's default CPU generator with init_seed for the construction and restores its state
// after (models/seeded_init.h): the weights depend on the seed alone, and the caller's stream is
// untouched; call it before any worker thread draws from that generator. The tokenizer is
// options.tokenizer, or for the -tiny configs the shipped assets/tokenizer/tiny.model
// (core/assets.h). A pretrained model is built in policy.dtype before its weights are copied in,
// so each tensor is converted once (a mixed-precision checkpoint's float32 modules stay
// bit-exact). Throws fibertune::Error for an unknown name or dtype, a missing tokenizer
// (the full pi05 needs PaliGemma's by path), a pretrained directory of another variant (checked
// from its config.json before any weights are read), or weights that do not fit (every problem
// in one message; see models/pi05_weights.h).
std::unique_ptr<PolicyModel> make_policy(const PolicyOptions& options);

}  // namespace fibertune
