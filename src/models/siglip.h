// SigLIP vision tower (So400m/14 in pi0.5) and PaliGemma's multi-modal projector.
// ref: HF transformers models/siglip/modeling_siglip.py; openpi src/openpi/models/siglip.py
//
// pixels [N, 3, S, S] in [-1, 1] -> Conv2d patch embedding (kernel = stride = patch, bias)
// -> + learned position embedding (no CLS token) -> `depth` pre-LN blocks
// (LN -> MHA with biases -> residual; LN -> fc1 -> GELU-tanh -> fc2 -> residual)
// -> post_layernorm -> [N, (S / patch)^2, width], patches row-major. No pooling head.
// Parameter names follow the checkpoint: embeddings.patch_embedding, embeddings.position_embedding,
// encoder.layers.{i}.{layer_norm1, self_attn.{q,k,v,out}_proj, layer_norm2, mlp.fc1, mlp.fc2},
// post_layernorm.
#pragma once

#include <torch/torch.h>

#include <cstdint>

#include "models/part_options.h"
#include "nn/mlp.h"

namespace fibertune {

class SiglipVisionEmbeddingsImpl : public torch::nn::Module {
 public:
  explicit SiglipVisionEmbeddingsImpl(const SiglipOptions& options);
  // [N, 3, S, S] -> [N, T, width]
  torch::Tensor forward(const torch::Tensor& pixels);

  SiglipOptions options;
  torch::nn::Conv2d patch_embedding{nullptr};
  torch::nn::Embedding position_embedding{nullptr};
};
TORCH_MODULE(SiglipVisionEmbeddings);

class SiglipAttentionImpl : public torch::nn::Module {
 public:
  explicit SiglipAttentionImpl(const SiglipOptions& options);
  // [N, T, width] -> [N, T, width], bidirectional.
  torch::Tensor forward(const torch::Tensor& x);

  SiglipOptions options;
  torch::nn::Linear q_proj{nullptr}, k_proj{nullptr}, v_proj{nullptr}, out_proj{nullptr};
};
TORCH_MODULE(SiglipAttention);

class SiglipEncoderLayerImpl : public torch::nn::Module {
 public:
  explicit SiglipEncoderLayerImpl(const SiglipOptions& options);
  torch::Tensor forward(const torch::Tensor& x);

  torch::nn::LayerNorm layer_norm1{nullptr}, layer_norm2{nullptr};
  SiglipAttention self_attn{nullptr};
  nn::VitMlp mlp{nullptr};
};
TORCH_MODULE(SiglipEncoderLayer);

class SiglipEncoderImpl : public torch::nn::Module {
 public:
  explicit SiglipEncoderImpl(const SiglipOptions& options);
  // With `recompute`, each layer's activations are recomputed in backward (nn/recompute.h).
  torch::Tensor forward(const torch::Tensor& x, bool recompute = false);

  torch::nn::ModuleList layers{nullptr};
};
TORCH_MODULE(SiglipEncoder);

// HF's SiglipVisionTransformer, the `vision_model` inside the vision tower.
class SiglipVisionTransformerImpl : public torch::nn::Module {
 public:
  explicit SiglipVisionTransformerImpl(const SiglipOptions& options);
  // pixels [N, 3, S, S] -> last hidden state after post_layernorm [N, T, width].
  // Throws fibertune::Error if the image is not 3 x S x S.
  torch::Tensor forward(const torch::Tensor& pixels, bool recompute = false);

  SiglipOptions options;
  SiglipVisionEmbeddings embeddings{nullptr};
  SiglipEncoder encoder{nullptr};
  torch::nn::LayerNorm post_layernorm{nullptr};
};
TORCH_MODULE(SiglipVisionTransformer);

// HF's SiglipVisionModel: only holds `vision_model` (checkpoint names `vision_tower.vision_model.*`).
class SiglipVisionModelImpl : public torch::nn::Module {
 public:
  explicit SiglipVisionModelImpl(const SiglipOptions& options);
  torch::Tensor forward(const torch::Tensor& pixels, bool recompute = false) { return vision_model(pixels, recompute); }

  SiglipVisionTransformer vision_model{nullptr};
};
TORCH_MODULE(SiglipVisionModel);

// PaliGemma's multi-modal projector: one Linear(vision width -> LM width) with bias and no
// activation. Its output goes to the LM unscaled. ref: pi05_lerobot.md section 1.1
class MultiModalProjectorImpl : public torch::nn::Module {
 public:
  MultiModalProjectorImpl(int64_t vision_width, int64_t lm_width);
  torch::Tensor forward(const torch::Tensor& x) { return nn::linear_as(linear, x); }

  torch::nn::Linear linear{nullptr};
};
TORCH_MODULE(MultiModalProjector);

}  // namespace fibertune
