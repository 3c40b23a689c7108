#include "nn/attention.h"

#include <cmath>
#include <limits>

#include "core/error.h"

namespace fibertune::nn {
namespace {

void check_shapes(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v) {
  check(q.dim() == 4 && k.dim() == 4 && v.dim() == 4, "attention: q, k, v must be [B, H, T, Dh], got ", q.sizes(), ", ",
        k.sizes(), ", ", v.sizes());
  check(k.sizes() == v.sizes(), "attention: k ", k.sizes(), " and v ", v.sizes(), " differ");
  check(q.size(0) == k.size(0) && q.size(3) == k.size(3), "attention: q ", q.sizes(), " and k ", k.sizes(),
        " disagree in batch or head size");
  check(q.size(1) % k.size(1) == 0, "attention: ", q.size(1), " query heads is not a multiple of ", k.size(1),
        " key/value heads");
}

// [B, Hkv, T, Dh] -> [B, H, T, Dh] by repeating each key/value head for its query group.
torch::Tensor expand_heads(const torch::Tensor& kv, int64_t heads) {
  const int64_t groups = heads / kv.size(1);
  if (groups == 1) return kv;
  return kv.unsqueeze(2)
      .expand({kv.size(0), kv.size(1), groups, kv.size(2), kv.size(3)})
      .reshape({kv.size(0), heads, kv.size(2), kv.size(3)});
}

}  // namespace

torch::Tensor attention_reference(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                                  const torch::Tensor& mask, std::optional<double> scale) {
  check_shapes(q, k, v);
  const double s = scale.value_or(1.0 / std::sqrt(static_cast<double>(q.size(3))));
  const auto key = expand_heads(k, q.size(1));
  const auto value = expand_heads(v, q.size(1));
  const bool reduced = q.scalar_type() != torch::kFloat && q.scalar_type() != torch::kDouble;
  auto scores = torch::matmul(q, key.transpose(-2, -1));  // [B, H, Tq, Tk]
  if (reduced) scores = scores.to(torch::kFloat);
  scores = scores * s;
  if (mask.defined()) {
    if (mask.scalar_type() == torch::kBool) {
      scores = scores.masked_fill(mask.logical_not(), -std::numeric_limits<float>::infinity());
    } else {
      scores = scores + mask.to(scores.scalar_type());
    }
  }
  auto probs = torch::softmax(scores, -1);
  // A row that attends to nothing (all masked) yields NaN from softmax; make it zero, as the
  // fused kernels do not define it either and callers never read such rows.
  if (mask.defined() && mask.scalar_type() == torch::kBool) probs = torch::nan_to_num(probs, 0.0);
  return torch::matmul(probs.to(value.scalar_type()), value);
}

torch::Tensor attention(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                        const torch::Tensor& mask, std::optional<double> scale) {
#if TORCH_VERSION_MAJOR > 2 || (TORCH_VERSION_MAJOR == 2 && TORCH_VERSION_MINOR >= 1)
  check_shapes(q, k, v);
  const auto key = expand_heads(k, q.size(1));
  const auto value = expand_heads(v, q.size(1));
  std::optional<at::Tensor> attn_mask;
  if (mask.defined()) attn_mask = mask.scalar_type() == torch::kBool ? mask : mask.to(q.scalar_type());
  return at::scaled_dot_product_attention(q, key, value, attn_mask, 0.0, false, scale);
#else
  return attention_reference(q, k, v, mask, scale);
#endif
}

}  // namespace fibertune::nn
