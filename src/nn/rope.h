// Rotary position embedding in the half-split ("rotate_half") form Gemma uses.
// ref: HF transformers models/gemma/modeling_gemma.py (GemmaRotaryEmbedding, apply_rotary_pos_emb)
//   inv_freq_i = theta^(-2i / D), i = 0 .. D/2 - 1;   angle = position * inv_freq
//   x' = x * cos([angle, angle]) + rotate_half(x) * sin([angle, angle]),
//   rotate_half([x1, x2]) = [-x2, x1]
#pragma once

#include <torch/torch.h>

#include <cstdint>

namespace fibertune::nn {

// cos and sin tables [B, 1, T, D] for positions [B, T] (any integer or float dtype), computed in
// `dtype`: float32 as HF does (also for bfloat16 models), float64 for float64 checks.
struct RopeTables {
  torch::Tensor cos, sin;
};
RopeTables rope_tables(const torch::Tensor& positions, int64_t head_dim, double theta = 10000.0,
                       torch::ScalarType dtype = torch::kFloat);

// x [B, H, T, D] rotated by the tables, in x's dtype. Throws fibertune::Error on shape mismatch.
torch::Tensor apply_rope(const torch::Tensor& x, const RopeTables& tables);

}  // namespace fibertune::nn
