#include "models/pi05_policy.h"

#include "core/error.h"
#include "models/pi05_weights.h"
#include "nn/shape_of.h"

namespace fibertune {
namespace {

// Puts the module in eval mode for its lifetime and restores the previous mode, also on a throw.
class EvalModeGuard {
 public:
  explicit EvalModeGuard(torch::nn::Module& module) : module_(module), was_training_(module.is_training()) {
    module_.eval();
  }
  ~EvalModeGuard() { module_.train(was_training_); }
  EvalModeGuard(const EvalModeGuard&) = delete;
  EvalModeGuard& operator=(const EvalModeGuard&) = delete;

 private:
  torch::nn::Module& module_;
  bool was_training_;
};

}  // namespace

Pi05Policy::Pi05Policy(Pi05 model, Tokenizer tokenizer, bool discrete_state)
    : model_(std::move(model)), tokenizer_(std::move(tokenizer)) {
  const auto& c = model_->config;
  prompt_.max_length = c.tokenizer_max_length;
  prompt_.discrete_state = discrete_state;
  // Ids past the embedding would index out of range in the first forward pass; say so now.
  check(tokenizer_.vocab_size() <= c.language.vocab, tokenizer_.path().string(), ": tokenizer has ",
        tokenizer_.vocab_size(), " pieces but ", c.name, "'s token embedding has ", c.language.vocab,
        " rows (policy.tokenizer must be the model's tokenizer)");
}

std::vector<std::pair<std::string, torch::Tensor>> Pi05Policy::trainable_parameters() {
  std::vector<std::pair<std::string, torch::Tensor>> out;
  for (auto& item : model_->named_parameters(/*recurse=*/true)) {
    if (item.value().requires_grad()) out.emplace_back(item.key(), item.value());
  }
  return out;
}

void Pi05Policy::check_batch(const Batch& batch, bool with_actions) const {
  const auto& c = model_->config;
  const int64_t s = c.vision.image_size;
  const auto dev = device();
  const auto& images = batch.images;
  check(images.defined() && images.dim() == 5 && images.size(1) >= 1 && images.size(1) <= c.num_cameras &&
            images.size(2) == 3 && images.size(3) == s && images.size(4) == s && images.is_floating_point(),
        c.name, ": batch.images must be float [B, C, 3, ", s, ", ", s, "] with 1 <= C <= ", c.num_cameras, ", got ",
        images.defined() ? std::string(c10::toString(images.scalar_type())) + " " : "", shape_of(images));
  check(images.device() == dev, c.name, ": batch.images is on ", images.device(), ", the policy on ", dev);
  const int64_t b = images.size(0), cams = images.size(1);
  const auto& masks = batch.image_masks;
  check(masks.defined() && masks.scalar_type() == torch::kBool && masks.sizes() == torch::IntArrayRef({b, cams}),
        c.name, ": batch.image_masks must be bool [", b, ", ", cams, "], got ",
        masks.defined() ? std::string(c10::toString(masks.scalar_type())) + " " : "", shape_of(masks));
  check(masks.device() == dev, c.name, ": batch.image_masks is on ", masks.device(), ", the policy on ", dev);
  check(static_cast<int64_t>(batch.tasks.size()) == b, c.name, ": batch.tasks has ", batch.tasks.size(),
        " entries for ", b, " images");
  if (prompt_.discrete_state) {
    const auto& state = batch.state;
    check(state.defined() && state.dim() == 2 && state.size(0) == b && state.is_floating_point(), c.name,
          ": batch.state must be float [", b, ", Ds], got ", shape_of(state));
    check(batch.state_dim >= 1 && batch.state_dim <= state.size(1) && batch.state_dim <= c.max_state_dim, c.name,
          ": batch.state_dim ", batch.state_dim, " outside [1, ", std::min(state.size(1), c.max_state_dim),
          "] (batch.state is ", state.sizes(), ", the policy's max_state_dim ", c.max_state_dim, ")");
  }
  if (with_actions) {
    const auto& actions = batch.actions;
    const int64_t h = c.chunk_size, a = c.max_action_dim;
    check(actions.defined() && actions.sizes() == torch::IntArrayRef({b, h, a}) && actions.is_floating_point(), c.name,
          ": batch.actions must be float [", b, ", ", h, ", ", a, "] (normalised, zero-padded), got ",
          shape_of(actions));
    check(actions.device() == dev, c.name, ": batch.actions is on ", actions.device(), ", the policy on ", dev);
    check(batch.action_dim >= 1 && batch.action_dim <= a, c.name, ": batch.action_dim ", batch.action_dim,
          " outside [1, ", a, "]");
  }
}

Pi05Observation Pi05Policy::observation(const Batch& batch) const {
  // The prompt needs only the real state entries; tokenising is host work, so on the CPU.
  torch::Tensor state;
  if (prompt_.discrete_state) state = batch.state.narrow(1, 0, batch.state_dim).to(torch::kCPU);
  const auto prompt = tokenize_pi05_prompts(tokenizer_, batch.tasks, state, prompt_);
  const auto dev = batch.images.device();
  return {batch.images, batch.image_masks, prompt.tokens.to(dev), prompt.mask.to(dev)};
}

PolicyTrainOutput Pi05Policy::forward_train(const Batch& batch, const PolicyHook& hook, at::Generator& generator) {
  check_batch(batch, /*with_actions=*/true);
  if (hook.enabled) hook_shape(hook);  // range checks with the seam's names
  const FiberTuneHook pi05_hook{hook.enabled, hook.layer, hook.camera};
  // The flow draw is made for the global batch and sliced to this batch's rows (nn/batch.h).
  const int64_t b = batch.size(), global = batch.global_size > 0 ? batch.global_size : b;
  check(batch.global_offset >= 0 && batch.global_offset + b <= global, "batch: rows [", batch.global_offset, ", ",
        batch.global_offset + b, ") are not inside its global batch of ", global);
  const auto drawn = draw_flow_sample(global, batch.actions.size(1), batch.actions.size(2), generator);
  const auto device = batch.actions.device();
  const FlowSample sample{drawn.noise.narrow(0, batch.global_offset, b).to(device),
                          drawn.time.narrow(0, batch.global_offset, b).to(device)};
  auto out = model_->forward_train(observation(batch), batch.actions, batch.action_dim, pi05_hook, sample);
  return {out.task_loss, out.hooked};
}

torch::Tensor Pi05Policy::sample_actions(const Batch& batch, at::Generator& generator) {
  check_batch(batch, /*with_actions=*/false);
  const EvalModeGuard eval_mode(*model_);
  torch::NoGradGuard no_grad;
  return model_->sample_actions(observation(batch), generator);
}

std::pair<int64_t, int64_t> Pi05Policy::hook_shape(const PolicyHook& hook) const {
  const auto& c = model_->config;
  check(hook.layer >= -1 && hook.layer < c.language.depth, c.name, ": hook layer ", hook.layer, " outside [-1, ",
        c.language.depth, ") (-1: the default, hidden_states[", c.hook_layer, "])");
  check(hook.camera >= 0 && hook.camera < c.num_cameras, c.name, ": hook camera ", hook.camera, " outside [0, ",
        c.num_cameras, ")");
  return {c.vision.num_patches(), c.language.width};
}

void Pi05Policy::save_pretrained(const std::filesystem::path& dir, std::optional<torch::ScalarType> dtype) {
  save_pi05_lerobot(*model_, dir, dtype);
}

torch::Device Pi05Policy::device() const { return model_->action_out_proj->weight.device(); }

void Pi05Policy::to(const torch::Device& device) { model_->to(device); }

}  // namespace fibertune
