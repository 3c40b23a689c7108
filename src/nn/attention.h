// Scaled dot-product attention, the one kernel every transformer here calls (SigLIP, Gemma,
// the pi0.5 action expert, RADIO, OpenVLA-OFT's Llama).
//
// Uses torch::scaled_dot_product_attention where LibTorch has it (2.x: fused flash /
// memory-efficient kernels on CUDA) and an exact composition of matmul + softmax otherwise
// (LibTorch 1.13). Both compute softmax(q k^T * scale + bias) v in the input dtype, with the
// softmax in float32 for reduced-precision inputs.
#pragma once

#include <torch/torch.h>

#include <optional>

namespace fibertune::nn {

// q [B, H, Tq, Dh]; k, v [B, Hkv, Tk, Dh] with H a multiple of Hkv (MQA / GQA: each group of
// H / Hkv query heads shares one key/value head). `mask`, when defined, is broadcastable to
// [B, H, Tq, Tk]: bool (true = attend) or an additive float bias. `scale` defaults to
// 1 / sqrt(Dh). Returns [B, H, Tq, Dh].
torch::Tensor attention(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                        const torch::Tensor& mask = {}, std::optional<double> scale = std::nullopt);

// The exact fallback, always available (tests compare the two where both exist).
torch::Tensor attention_reference(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                                  const torch::Tensor& mask = {}, std::optional<double> scale = std::nullopt);

}  // namespace fibertune::nn
