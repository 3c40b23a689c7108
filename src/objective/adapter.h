// The fixed adapter g (Section 3.3, Appendix B.4): a per-token MLP
//   LayerNorm(d) -> Linear(d, h) -> SiLU -> Linear(h, h) -> SiLU -> Linear(h, d_t)
// in BlindVLA's alignment-projector layout (without its dropout, which its frozen, eval-mode
// projector never applies). Randomly initialised from a seed with PyTorch's default Linear
// init, then frozen: gradients pass through it to the tokens, no weight gradient is computed.
#pragma once

#include <torch/torch.h>

#include <cstdint>

namespace fibertune {

struct FixedAdapterOptions {
  FixedAdapterOptions(int64_t in_features, int64_t out_features)
      : in_features_(in_features), out_features_(out_features) {}
  TORCH_ARG(int64_t, in_features);    // d: student token width
  TORCH_ARG(int64_t, out_features);   // d_t: teacher token width
  TORCH_ARG(int64_t, hidden) = 2048;  // h: the paper's adapter width
  TORCH_ARG(uint64_t, seed) = 0;      // init seed; the same seed gives the same g anywhere
  TORCH_ARG(double, layer_norm_eps) = 1e-5;
};

class FixedAdapterImpl : public torch::nn::Module {
 public:
  explicit FixedAdapterImpl(const FixedAdapterOptions& options);

  // [..., d] -> [..., d_t]
  torch::Tensor forward(const torch::Tensor& tokens);

  // Re-draws the weights from options.seed (on CPU, so every device gets the same g).
  void reset_from_seed();

  FixedAdapterOptions options;
  torch::nn::LayerNorm ln{nullptr};
  torch::nn::Linear fc1{nullptr}, fc2{nullptr}, fc3{nullptr};
};
TORCH_MODULE(FixedAdapter);

}  // namespace fibertune
