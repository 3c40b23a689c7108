#include "models/siglip.h"

#include "core/error.h"
#include "nn/attention.h"
#include "nn/recompute.h"

namespace fibertune {

SiglipVisionEmbeddingsImpl::SiglipVisionEmbeddingsImpl(const SiglipOptions& options_) : options(options_) {
  check(options.patch_size > 0 && options.image_size % options.patch_size == 0, "SigLIP: image size ",
        options.image_size, " is not a multiple of the patch size ", options.patch_size);
  patch_embedding = register_module(
      "patch_embedding",
      torch::nn::Conv2d(
          torch::nn::Conv2dOptions(3, options.width, options.patch_size).stride(options.patch_size).bias(true)));
  position_embedding =
      register_module("position_embedding", torch::nn::Embedding(options.num_patches(), options.width));
}

torch::Tensor SiglipVisionEmbeddingsImpl::forward(const torch::Tensor& pixels) {
  // The stride = kernel VALID convolution as one matmul over non-overlapping patches: the same
  // sums as Conv2d, with no im2col copy and none of the CPU convolution backends (their raw
  // allocations do not mix with a caching CPU allocator in LibTorch 1.13).
  // [N, 3, g p, g p] -> [N, g, g, 3, p, p] -> [N, g * g, 3 p p], patches row-major over the grid.
  const int64_t n = pixels.size(0), p = options.patch_size, g = options.grid();
  const auto& w = patch_embedding->weight;  // [W, 3, p, p]
  const auto x =
      pixels.to(w.scalar_type()).reshape({n, 3, g, p, g, p}).permute({0, 2, 4, 1, 3, 5}).reshape({n, g * g, 3 * p * p});
  const auto tokens =
      torch::addmm(patch_embedding->bias, x.reshape({n * g * g, 3 * p * p}), w.reshape({w.size(0), -1}).t());
  return tokens.view({n, g * g, w.size(0)}) + position_embedding->weight.unsqueeze(0);
}

SiglipAttentionImpl::SiglipAttentionImpl(const SiglipOptions& options_) : options(options_) {
  check(options.width % options.heads == 0, "SigLIP: width ", options.width, " is not divisible by ", options.heads,
        " heads");
  q_proj = register_module("q_proj", torch::nn::Linear(options.width, options.width));
  k_proj = register_module("k_proj", torch::nn::Linear(options.width, options.width));
  v_proj = register_module("v_proj", torch::nn::Linear(options.width, options.width));
  out_proj = register_module("out_proj", torch::nn::Linear(options.width, options.width));
}

torch::Tensor SiglipAttentionImpl::forward(const torch::Tensor& x) {
  const int64_t n = x.size(0), t = x.size(1), h = options.heads, dh = options.width / options.heads;
  const auto heads = [&](torch::nn::Linear& proj) { return proj(x).view({n, t, h, dh}).transpose(1, 2); };
  const auto out = nn::attention(heads(q_proj), heads(k_proj), heads(v_proj));  // [N, H, T, Dh], scale Dh^-0.5
  return out_proj(out.transpose(1, 2).reshape({n, t, options.width}));
}

SiglipEncoderLayerImpl::SiglipEncoderLayerImpl(const SiglipOptions& options) {
  const auto ln = torch::nn::LayerNormOptions({options.width}).eps(options.layer_norm_eps);
  layer_norm1 = register_module("layer_norm1", torch::nn::LayerNorm(ln));
  self_attn = register_module("self_attn", SiglipAttention(options));
  layer_norm2 = register_module("layer_norm2", torch::nn::LayerNorm(ln));
  mlp = register_module("mlp", nn::VitMlp(nn::VitMlpOptions(options.width, options.mlp)));
}

torch::Tensor SiglipEncoderLayerImpl::forward(const torch::Tensor& x) {
  auto h = x + self_attn(layer_norm1(x));
  return h + mlp(layer_norm2(h));
}

SiglipEncoderImpl::SiglipEncoderImpl(const SiglipOptions& options) {
  layers = register_module("layers", torch::nn::ModuleList());
  for (int64_t i = 0; i < options.depth; ++i) layers->push_back(SiglipEncoderLayer(options));
}

torch::Tensor SiglipEncoderImpl::forward(const torch::Tensor& x, bool recompute) {
  auto h = x;
  for (const auto& module : *layers) {
    auto layer = std::dynamic_pointer_cast<SiglipEncoderLayerImpl>(module);
    if (recompute) {
      h = nn::recompute([layer](const std::vector<torch::Tensor>& in) { return std::vector{layer->forward(in[0])}; },
                        {h}, layer->parameters())[0];
    } else {
      h = layer->forward(h);
    }
  }
  return h;
}

SiglipVisionTransformerImpl::SiglipVisionTransformerImpl(const SiglipOptions& options_) : options(options_) {
  embeddings = register_module("embeddings", SiglipVisionEmbeddings(options));
  encoder = register_module("encoder", SiglipEncoder(options));
  post_layernorm = register_module(
      "post_layernorm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({options.width}).eps(options.layer_norm_eps)));
}

torch::Tensor SiglipVisionTransformerImpl::forward(const torch::Tensor& pixels, bool recompute) {
  check(pixels.dim() == 4 && pixels.size(1) == 3 && pixels.size(2) == options.image_size &&
            pixels.size(3) == options.image_size,
        "SigLIP: images must be [N, 3, ", options.image_size, ", ", options.image_size, "], got ", pixels.sizes());
  return post_layernorm(encoder(embeddings(pixels), recompute));
}

SiglipVisionModelImpl::SiglipVisionModelImpl(const SiglipOptions& options) {
  vision_model = register_module("vision_model", SiglipVisionTransformer(options));
}

MultiModalProjectorImpl::MultiModalProjectorImpl(int64_t vision_width, int64_t lm_width) {
  linear = register_module("linear", torch::nn::Linear(vision_width, lm_width));
}

}  // namespace fibertune
