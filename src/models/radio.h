// C-RADIOv3 (NVlabs/RADIO), the frozen vision teacher: a ViT with a CPE position embedding.
//
// The model is RADIO's timm ViT with its patch embedding, class token and position embedding
// replaced by a `ViTPatchGenerator` (ref: NVlabs/RADIO radio/enable_cpe_support.py):
//   images [B, 3, H, W] in [0, 1]
//   -> input conditioner (x - mean) / std, OpenAI-CLIP statistics  (radio/input_conditioner.py)
//   -> patches [B, N, 3 p p], channel-major inside a patch, N = (H/p)(W/p)
//   -> embedder (Linear, no bias) + CPE position embedding        (radio/vit_patch_generator.py)
//   -> prepend num_cls + num_registers learned tokens              (radio/cls_token.py)
//   -> depth x pre-norm block with LayerScale                      (timm Block)
//   -> drop the prefix tokens, optional feature normalizer         (radio/radio_model.py)
//   -> features [B, N, D]
//
// Module parameter names are the checkpoint's, below the prefixes a layout adds:
//   HF `nvidia/C-RADIOv3-L` safetensors (hf_model.py): `radio_model.model.*`,
//     `radio_model.input_conditioner.*`, `radio_model.feature_normalizer.*`;
//   torch hub `.pth.tar` state dicts saved as safetensors (hubconf.py): `base_model.*`,
//     `input_conditioner.*`, `_feature_normalizer.*`.
// Below `model.`: `patch_generator.embedder.weight` [D, 3 p p], `patch_generator.pos_embed`
// [1, G*G, D], `patch_generator.cls_token.token` [num_cls + num_registers, D],
// `blocks.N.{norm1,norm2}.{weight,bias}`, `blocks.N.attn.{qkv,proj}.{weight,bias}`,
// `blocks.N.mlp.{fc1,fc2}.{weight,bias}`, `blocks.N.{ls1,ls2}.grandma` (RADIO renames timm's
// LayerScale `gamma` to `grandma`; `gamma` is accepted too, as RADIO's own loader does).
//
// The teacher is frozen: parameters have requires_grad = false, the module is in eval mode and
// every forward runs under torch::NoGradGuard. Only RADIO's eval-mode behaviour exists here (the
// training-time random position viewports and position dropout are not part of a teacher).
#pragma once

#include <torch/torch.h>

#include <array>
#include <filesystem>
#include <map>
#include <string>
#include <string_view>
#include <vector>

namespace fibertune::safetensors {
class Checkpoint;
}

namespace fibertune {

struct RadioOptions {
  int64_t patch_size = 16;
  int64_t width = 1024;  // D
  int64_t depth = 24;
  int64_t heads = 16;
  int64_t mlp_dim = 4096;
  // Side of the stored position-embedding grid: max_resolution / patch_size (2048 / 16).
  int64_t pos_grid = 128;
  // One summary token per distillation teacher (CLIP, SigLIP2, DINOv2, SAM) and registers.
  int64_t num_cls_tokens = 4;
  int64_t num_registers = 4;
  double norm_eps = 1e-6;
  // OpenAI-CLIP statistics; the checkpoint's input_conditioner buffers override them.
  std::array<double, 3> mean = {0.48145466, 0.4578275, 0.40821073};
  std::array<double, 3> std = {0.26862954, 0.26130258, 0.27577711};
  // Final LayerNorm `model.norm` (RADIO replaces it with Identity unless trained with
  // `model_norm`; load_radio switches it on when the checkpoint has it).
  bool final_norm = false;
  // `feature_normalizer.{mean [D], tx [D, D]}`: features -> (f - mean) tx^T. Present only in
  // some releases; load_radio switches it on when the checkpoint has it.
  bool feature_normalizer = false;

  int64_t num_prefix_tokens() const { return num_cls_tokens + num_registers; }
};

// Named variants: "radio-l" (C-RADIOv3-L: ViT-L/16, 319,934,464 backbone parameters in the
// checkpoint) and "radio-tiny" (the same code at test size: patch 8, width 32, depth 2, 4 heads,
// 8 x 8 position grid, 2 + 2 prefix tokens). Throws naming the known variants otherwise.
RadioOptions radio_options(std::string_view name);

// ---------------------------------------------------------------------------------------------
// Modules. Each registers its parameters under the checkpoint's names.

// Learned prefix tokens: parameter `token` [num_cls + num_registers, D].
struct RadioClsTokenImpl : torch::nn::Module {
  RadioClsTokenImpl(int64_t count, int64_t width);
  // [B, N, D] -> [B, count + N, D]
  torch::Tensor forward(const torch::Tensor& x);

  torch::Tensor token;
};
TORCH_MODULE(RadioClsToken);

// Intermediates of one encode, by name, for parity checks (all [B, ...] float tensors):
// "conditioned" [B, 3, H, W], "patch_embed" [B, N, D], "pos_embed" [1, N, D] (resampled),
// "tokens" [B, P + N, D] (prefix prepended), "block.K" [B, P + N, D], "features" [B, N, D].
using RadioTrace = std::map<std::string, torch::Tensor>;

struct RadioPatchGeneratorImpl : torch::nn::Module {
  explicit RadioPatchGeneratorImpl(const RadioOptions& options);
  // Conditioned images [B, 3, H, W] -> tokens [B, P + N, D].
  torch::Tensor forward(const torch::Tensor& x, RadioTrace* trace = nullptr);
  // The stored grid resampled for an input of rows x cols patches, [1, rows * cols, D].
  torch::Tensor position_embedding(int64_t rows, int64_t cols) const;

  RadioOptions options;
  torch::nn::Linear embedder{nullptr};
  torch::Tensor pos_embed;  // [1, G * G, D]
  RadioClsToken cls_token{nullptr};
};
TORCH_MODULE(RadioPatchGenerator);

// LayerScale with RADIO's parameter name: x * grandma.
struct RadioLayerScaleImpl : torch::nn::Module {
  explicit RadioLayerScaleImpl(int64_t width);
  torch::Tensor forward(const torch::Tensor& x) { return x * grandma; }

  torch::Tensor grandma;  // [D]
};
TORCH_MODULE(RadioLayerScale);

// timm Attention: fused qkv with bias, no q/k norm, output projection.
struct RadioAttentionImpl : torch::nn::Module {
  RadioAttentionImpl(int64_t width, int64_t heads);
  torch::Tensor forward(const torch::Tensor& x);  // [B, T, D] -> [B, T, D]

  int64_t heads;
  torch::nn::Linear qkv{nullptr}, proj{nullptr};
};
TORCH_MODULE(RadioAttention);

// timm Mlp: fc1 -> exact (erf) GELU -> fc2.
struct RadioMlpImpl : torch::nn::Module {
  RadioMlpImpl(int64_t width, int64_t hidden);
  torch::Tensor forward(const torch::Tensor& x);

  torch::nn::Linear fc1{nullptr}, fc2{nullptr};
};
TORCH_MODULE(RadioMlp);

// timm Block: x + ls1(attn(norm1(x))), then + ls2(mlp(norm2(.))).
struct RadioBlockImpl : torch::nn::Module {
  explicit RadioBlockImpl(const RadioOptions& options);
  torch::Tensor forward(const torch::Tensor& x);

  torch::nn::LayerNorm norm1{nullptr}, norm2{nullptr};
  RadioAttention attn{nullptr};
  RadioLayerScale ls1{nullptr}, ls2{nullptr};
  RadioMlp mlp{nullptr};
};
TORCH_MODULE(RadioBlock);

// The backbone, `model.*`: patch generator, blocks, optional final norm.
struct RadioVitImpl : torch::nn::Module {
  explicit RadioVitImpl(const RadioOptions& options);
  // Conditioned images [B, 3, H, W] -> all tokens [B, P + N, D].
  torch::Tensor forward(const torch::Tensor& x, RadioTrace* trace = nullptr);

  RadioOptions options;
  RadioPatchGenerator patch_generator{nullptr};
  torch::nn::ModuleList blocks{nullptr};
  torch::nn::LayerNorm norm{nullptr};  // only when options.final_norm
};
TORCH_MODULE(RadioVit);

// The whole teacher: `model.*`, `input_conditioner.{norm_mean,norm_std}` [3, 1, 1] and,
// when enabled, `feature_normalizer.{mean,tx}`. Constructed frozen and in eval mode.
struct RadioImpl : torch::nn::Module {
  explicit RadioImpl(RadioOptions options);

  // images [B, 3, H, W], float in [0, 1], H and W multiples of the patch size
  // -> spatial features [B, (H/p)(W/p), D], row-major over the patch grid, prefix tokens
  // dropped. Runs without gradients. Throws naming the expected shape on other input.
  torch::Tensor encode(const torch::Tensor& images, RadioTrace* trace = nullptr);
  // encode() with autograd, for pretraining a teacher (the parameters' requires_grad decides
  // what trains); the module stays in eval mode (RADIO's blocks have no dropout here).
  torch::Tensor features(const torch::Tensor& images, RadioTrace* trace = nullptr);
  torch::Tensor forward(const torch::Tensor& images) { return encode(images); }

  const RadioOptions& options() const { return options_; }
  int64_t dim() const { return options_.width; }
  // Tokens encode() returns for an H x W input.
  int64_t num_tokens(int64_t height, int64_t width) const;

  RadioVit model{nullptr};
  std::shared_ptr<torch::nn::Module> input_conditioner;   // buffers norm_mean, norm_std [3, 1, 1]
  std::shared_ptr<torch::nn::Module> feature_normalizer;  // buffers mean [D], tx [D, D]; or null

 private:
  RadioOptions options_;
  torch::Tensor norm_mean_, norm_std_;  // the conditioner's buffers (shared storage)
  torch::Tensor feature_mean_, feature_tx_;
};
TORCH_MODULE(Radio);

// ---------------------------------------------------------------------------------------------
// Loading.

// Which prefixes a checkpoint uses; detected from its names.
enum class RadioLayout { kHuggingFace, kTorchHub };

struct RadioLoadReport {
  RadioLayout layout = RadioLayout::kHuggingFace;
  int64_t loaded = 0;                // tensors copied into the model
  std::vector<std::string> ignored;  // known names encode() does not use (adaptors, summary_idxs, ...)
};

// The layout of `checkpoint`, or throws "CHECKPOINT: no RADIO tensors (expected names under
// radio_model.model. or base_model.)".
RadioLayout detect_radio_layout(const safetensors::Checkpoint& checkpoint);

// Copies every tensor of `checkpoint` into `radio` (converting F32 / F16 / BF16 / F64 to the
// model's dtype). Names RADIO has but encode() does not use are listed in the report;
// `input_conditioner.*` may be absent (RADIO's CLIP defaults then stay). Missing,
// unexpected and mis-shaped names are collected and thrown as one fibertune::Error naming the
// checkpoint and each offending name.
RadioLoadReport load_radio_weights(Radio& radio, const safetensors::Checkpoint& checkpoint);

// Opens a checkpoint (a .safetensors file, an index .json or a directory), switches on the
// optional parts the checkpoint carries (final norm, feature normalizer) on top of `options`,
// builds the frozen model and loads it. Errors as load_radio_weights.
Radio load_radio(const std::filesystem::path& path, RadioOptions options, RadioLoadReport* report = nullptr);

}  // namespace fibertune
