// pi0.5 (Physical Intelligence; LeRobot's PI05Policy): a PaliGemma VLM (SigLIP + Gemma 2B) over
// the prefix [image tokens per camera; language tokens] and a Gemma-300M action expert over the
// suffix [action tokens], sharing attention per layer, trained by flow matching.
// ref: pi05_lerobot.md sections 1 and 5; LeRobot policies/pi05/modeling_pi05.py (PI05Pytorch);
//      openpi src/openpi/models/pi0.py
//
// Sequence: prefix = C cameras x T_img tokens, then L language tokens, all bidirectional
// (ar = 0); suffix = H action tokens that see every valid prefix token and each other
// (ar = [1, 0, ...]); the prefix never sees the suffix. Positions are cumsum(valid) - 1, so
// masked cameras and pad tokens do not advance them.
//
// FiberTune hook: the image-token hidden states of one camera in HF's hidden_states[L] of the
// prefix tower, i.e. the residual stream after L decoder layers (before any final norm; L = 0 is
// the projector output). The default L = 8 follows "prefix layer 8" as hidden_states[8] (the
// output of 0-indexed layer 7). They come from the same forward pass that computes the task
// loss, with their autograd graph. Because the prefix never attends to the suffix, the hooked
// states on valid tokens do not depend on the flow time or the noise. Masked cameras' hooked
// states carry no meaning (uniform attention over masked logits).
//
// Parameter names are the checkpoint's (lerobot/pi05_base without the `model.` prefix):
// paligemma_with_expert.paligemma.model.{vision_tower.vision_model, multi_modal_projector,
// language_model}, paligemma_with_expert.gemma_expert.model, action_in_proj, action_out_proj,
// time_mlp_in, time_mlp_out. The tied PaliGemma lm_head is language_model.embed_tokens here and
// the expert's unused lm_head is not held (models/pi05_weights.h maps both).
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "models/configs.h"
#include "models/gemma.h"
#include "models/siglip.h"

namespace fibertune {

// What the policy sees. Image preprocessing (resize with pad to S, x * 2 - 1) and the prompt
// (tokenizer, discretised state) happen before.
struct Pi05Observation {
  torch::Tensor images;       // [B, C, 3, S, S] float in [-1, 1]
  torch::Tensor image_masks;  // [B, C] bool, false = empty camera slot
  torch::Tensor tokens;       // [B, L] int64 prompt ids
  torch::Tensor token_masks;  // [B, L] bool, false = padding

  Pi05Observation to(const torch::Device& device) const;
};

// Which hidden states the training pass returns besides the loss.
struct FiberTuneHook {
  bool enabled = true;
  int64_t layer = -1;  // HF hidden_states index in [0, depth); -1 = the config's hook_layer
  int64_t camera = 0;  // camera slot
};

// The flow-matching draw: noise eps [B, H, A_max] ~ N(0, I) and time t [B] in [0.001, 1].
struct FlowSample {
  torch::Tensor noise;
  torch::Tensor time;
};

// Draws eps ~ N(0, I) and t = Beta(1.5, 1) * 0.999 + 0.001 on the CPU from `generator` (so a
// seed gives the same draw on every device). Beta(a, 1) is sampled exactly as U^(1/a).
// ref: pi05_lerobot.md 1.8 (openpi pi0.py compute_loss)
FlowSample draw_flow_sample(int64_t batch, int64_t horizon, int64_t action_dim, at::Generator& generator);

// A CPU generator seeded with `seed`.
at::Generator make_generator(uint64_t seed);

struct Pi05TrainOutput {
  torch::Tensor task_loss;  // scalar float32: MSE(v_t, eps - a) over the real action dims
  torch::Tensor hooked;     // [B, T_img, width_vlm] float32 (undefined if the hook is off)
  torch::Tensor v_t;        // [B, H, A_max] float32 predicted velocity
};

// Named intermediates for parity checks (tests/fixtures/models/make_pi05_parity.py writes the
// same names): prefix_embeds, prefix_valid,
// suffix_embeds, adarms_cond, positions, hidden.prefix.{k} (k = 0..depth), hidden.suffix.{k}
// (k = 0..depth-1), suffix_out, v_t, loss.
using Pi05Trace = std::map<std::string, torch::Tensor>;

// The per-layer prefix keys and values (post-RoPE) one denoising step attends to; never mutated.
struct Pi05PrefixCache {
  std::vector<torch::Tensor> k, v;  // per layer [B, 1, T_prefix, Dh]
  torch::Tensor valid;              // [B, T_prefix] bool
};

class PaliGemmaModelImpl : public torch::nn::Module {
 public:
  explicit PaliGemmaModelImpl(const Pi05Config& config);

  SiglipVisionModel vision_tower{nullptr};
  MultiModalProjector multi_modal_projector{nullptr};
  GemmaModel language_model{nullptr};
};
TORCH_MODULE(PaliGemmaModel);

// PaliGemmaForConditionalGeneration without its lm_head (tied to embed_tokens; unused by pi0.5).
class PaliGemmaImpl : public torch::nn::Module {
 public:
  explicit PaliGemmaImpl(const Pi05Config& config);
  PaliGemmaModel model{nullptr};
};
TORCH_MODULE(PaliGemma);

// GemmaForCausalLM without its (unused) lm_head: the action expert.
class GemmaExpertImpl : public torch::nn::Module {
 public:
  explicit GemmaExpertImpl(const GemmaOptions& options);
  GemmaModel model{nullptr};
};
TORCH_MODULE(GemmaExpert);

class PaliGemmaWithExpertImpl : public torch::nn::Module {
 public:
  explicit PaliGemmaWithExpertImpl(const Pi05Config& config);
  PaliGemma paligemma{nullptr};
  GemmaExpert gemma_expert{nullptr};
};
TORCH_MODULE(PaliGemmaWithExpert);

class Pi05Impl : public torch::nn::Module {
 public:
  // Random initialisation (LibTorch defaults; norms and adaRMS denses zero) in float32.
  explicit Pi05Impl(const Pi05Config& config);

  // The training pass: x_t = t eps + (1 - t) a, v_t = expert(prefix, x_t, t), task loss
  // MSE(v_t, eps - a) over actions[..., :action_dim] (0 = all A_max; LeRobot's truncation,
  // action_is_pad is not used), and the hooked tokens. actions [B, H, A_max].
  // Throws fibertune::Error on shape / dtype mismatches, naming the tensor.
  Pi05TrainOutput forward_train(const Pi05Observation& obs, const torch::Tensor& actions, int64_t action_dim,
                                const FiberTuneHook& hook, const FlowSample& sample, Pi05Trace* trace = nullptr);
  // The same with eps and t drawn from `generator`.
  Pi05TrainOutput forward_train(const Pi05Observation& obs, const torch::Tensor& actions, int64_t action_dim,
                                const FiberTuneHook& hook, at::Generator& generator);

  // Euler integration of the flow from t = 1 (noise) to 0 in num_inference_steps steps
  // (dt = -1/steps), reusing one prefix KV cache; runs without grad. noise [B, H, A_max].
  // Returns x_0 [B, H, A_max] float32 (the caller slices to the real action dim).
  torch::Tensor sample_actions(const Pi05Observation& obs, const torch::Tensor& noise);
  // The same with the noise drawn from `generator` (CPU): deterministic for a fixed seed.
  torch::Tensor sample_actions(const Pi05Observation& obs, at::Generator& generator);

  // The prefix-only pass that fills the cache (exact: the prefix never sees the suffix).
  Pi05PrefixCache encode_prefix(const Pi05Observation& obs);
  // One expert-only pass over the suffix: velocity v_t [B, H, A_max] float32 at times t [B].
  torch::Tensor denoise_step(const Pi05PrefixCache& cache, const torch::Tensor& x_t, const torch::Tensor& time);

  // Image tokens [B, C * T_img, width_vlm] and the prefix embedding + validity.
  torch::Tensor embed_images(const torch::Tensor& images);
  std::pair<torch::Tensor, torch::Tensor> embed_prefix(const Pi05Observation& obs);
  // silu(time_mlp_out(silu(time_mlp_in(sincos(t))))) [B, width_expert]. ref: pi05_lerobot.md 1.7
  torch::Tensor time_conditioning(const torch::Tensor& time);

  // float32 everywhere (kFloat), or bfloat16 with the modules LeRobot keeps in float32
  // (kBFloat16): vision tower, projector, every input/post-attention layernorm (the expert's
  // adaRMS denses included) and both final norms; action_out_proj also stays float32 since the
  // velocity head runs in float32. Throws for other dtypes.
  void set_precision(torch::ScalarType dtype);
  // requires_grad off for SigLIP (freeze_vision_encoder) or for all of PaliGemma
  // (train_expert_only: the expert, action_in/out_proj and the time MLP keep training).
  void set_frozen(bool freeze_vision_encoder, bool train_expert_only);

  // Per-layer activation recompute in the VLM, the expert and SigLIP (nn/recompute.h).
  bool gradient_checkpointing = false;

  Pi05Config config;
  PaliGemmaWithExpert paligemma_with_expert{nullptr};
  torch::nn::Linear action_in_proj{nullptr}, action_out_proj{nullptr};
  torch::nn::Linear time_mlp_in{nullptr}, time_mlp_out{nullptr};

  GemmaModelImpl& language_model() { return *paligemma_with_expert->paligemma->model->language_model; }
  GemmaModelImpl& expert() { return *paligemma_with_expert->gemma_expert->model; }

 private:
  void check_observation(const Pi05Observation& obs) const;
  // The flow-matching arithmetic and the velocity head run in float32 (float64 when the whole
  // model was cast to float64 for reference checks); RoPE angles likewise.
  torch::ScalarType flow_dtype() const;
  torch::ScalarType rope_dtype() const { return flow_dtype(); }
  torch::Tensor velocity(const torch::Tensor& suffix_hidden, const torch::Tensor& cond, Pi05Trace* trace);
};
TORCH_MODULE(Pi05);

}  // namespace fibertune
