#include "nn/rope.h"

#include "core/error.h"

namespace fibertune::nn {

RopeTables rope_tables(const torch::Tensor& positions, int64_t head_dim, double theta, torch::ScalarType dtype) {
  check(positions.dim() == 2, "rope: positions must be [B, T], got ", positions.sizes());
  check(head_dim > 0 && head_dim % 2 == 0, "rope: head_dim must be even, got ", head_dim);
  const auto longs = torch::TensorOptions().dtype(torch::kLong).device(positions.device());
  // Same arithmetic as HF: 1 / theta^(arange(0, D, 2) / D), angles in float32.
  const auto inv_freq = 1.0 / torch::pow(theta, torch::arange(0, head_dim, 2, longs).to(dtype) / head_dim);
  const auto angle = positions.to(dtype).unsqueeze(-1) * inv_freq;  // [B, T, D/2]
  const auto emb = torch::cat({angle, angle}, -1).unsqueeze(1);     // [B, 1, T, D]
  return {emb.cos(), emb.sin()};
}

torch::Tensor apply_rope(const torch::Tensor& x, const RopeTables& tables) {
  check(x.dim() == 4 && tables.cos.dim() == 4 && x.size(0) == tables.cos.size(0) && x.size(2) == tables.cos.size(2) &&
            x.size(3) == tables.cos.size(3),
        "rope: x ", x.sizes(), " does not match tables ", tables.cos.sizes());
  const int64_t half = x.size(3) / 2;
  const auto rotated = torch::cat({-x.narrow(3, half, half), x.narrow(3, 0, half)}, 3);
  const auto cos = tables.cos.to(x.scalar_type());
  const auto sin = tables.sin.to(x.scalar_type());
  return x * cos + rotated * sin;
}

}  // namespace fibertune::nn
