// pi0.5 as a PolicyModel (models/policy.h): a Pi05 with its tokenizer and prompt options.
//
// The seam's Batch becomes a Pi05Observation here: images and camera masks pass through as
// they are (the loader already resized with padding to S and mapped to [-1, 1]); the prompt is
// built on the CPU from the batch's task text and, with discrete_state, its first state_dim
// state entries (models/pi05_prompt.h), then moved to the policy's device. The loss is taken
// over the batch's real action dims (LeRobot's truncation).
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "models/pi05.h"
#include "models/pi05_prompt.h"
#include "models/policy.h"
#include "models/tokenizer.h"
#include "nn/batch.h"

namespace fibertune {

class Pi05Policy : public PolicyModel {
 public:
  // Takes the model as it is (precision, freezing and checkpointing already applied; see
  // make_policy). prompt.max_length is set from the model's tokenizer_max_length. Throws
  // fibertune::Error when the tokenizer's vocabulary is larger than the model's embedding.
  Pi05Policy(Pi05 model, Tokenizer tokenizer, bool discrete_state);

  std::string architecture() const override { return "pi05"; }
  std::string config_name() const override { return model_->config.name; }
  torch::nn::Module& module() override { return *model_; }
  // Module names, which are the checkpoint's (LeRobot's layout after fine-tuning, without the
  // `model.` prefix; the token embedding under its own name, not the tied lm_head).
  std::vector<std::pair<std::string, torch::Tensor>> trainable_parameters() override;

  // Validates `batch` (check_batch), builds the observation and runs Pi05::forward_train with
  // the batch's action_dim and the hook (layer -1: the config's hook_layer). The hooked tokens
  // are [B, (S / patch)^2, width_vlm] float32.
  PolicyTrainOutput forward_train(const Batch& batch, const PolicyHook& hook, at::Generator& generator) override;
  // Euler sampling (num_inference_steps) in eval mode without grad; the module's previous
  // train/eval mode is restored afterwards, also when it throws.
  torch::Tensor sample_actions(const Batch& batch, at::Generator& generator) override;

  int64_t image_size() const override { return model_->config.vision.image_size; }
  int64_t max_cameras() const override { return model_->config.num_cameras; }
  int64_t horizon() const override { return model_->config.chunk_size; }
  int64_t max_action_dim() const override { return model_->config.max_action_dim; }
  int64_t max_state_dim() const override { return model_->config.max_state_dim; }
  // T = (S / patch)^2, d = the language model's width. Throws for a layer outside
  // [-1, depth) or a camera outside [0, max_cameras()).
  std::pair<int64_t, int64_t> hook_shape(const PolicyHook& hook) const override;

  // LeRobot's layout through save_pi05_lerobot (no expert lm_head: it is not held).
  void save_pretrained(const std::filesystem::path& dir, std::optional<torch::ScalarType> dtype) override;

  torch::Device device() const override;
  void to(const torch::Device& device) override;

  // Throws fibertune::Error naming the tensor (batch.images, batch.image_masks, batch.state,
  // batch.actions, batch.tasks, batch.state_dim, batch.action_dim) when the batch does not fit:
  //   images [B, C, 3, S, S] floating point, 1 <= C <= max_cameras(), on device();
  //   image_masks [B, C] bool on device(); tasks B strings;
  //   with discrete_state: state [B, Ds] floating point with 1 <= state_dim <= min(Ds, max_state_dim());
  //   with `with_actions`: actions [B, H, A_max] floating point on device(), 1 <= action_dim <= A_max.
  void check_batch(const Batch& batch, bool with_actions) const;
  // The observation of `batch` on device(): its images and masks, and the tokenised prompts.
  Pi05Observation observation(const Batch& batch) const;

  Pi05& model() { return model_; }
  const Tokenizer& tokenizer() const { return tokenizer_; }
  const Pi05PromptOptions& prompt_options() const { return prompt_; }

 private:
  Pi05 model_;
  Tokenizer tokenizer_;
  Pi05PromptOptions prompt_;
};

}  // namespace fibertune
