// Gemma's RMSNorm and its time-conditioned variant (adaRMSNorm, pi0.5's action expert).
//
//   plain:     y = x * rsqrt(mean(x^2) + eps) * (1 + w)            ref: HF GemmaRMSNorm
//   adaptive:  [scale, shift, gate] = dense(cond)                    ref: LeRobot PiGemmaRMSNorm,
//              y = x * rsqrt(mean(x^2) + eps) * (1 + scale) + shift       openpi gemma.py RMSNorm
// Both normalise in float32 and cast back to the input dtype (so a float32 norm inside a
// bfloat16 tower keeps its precision). The plain weight is zero-initialised (the "1 + w"
// convention); the adaptive dense is zero-initialised too, making a fresh adaRMSNorm the
// identity modulation with gate 0.
#pragma once

#include <torch/torch.h>

#include <cstdint>

namespace fibertune::nn {

// x * rsqrt(mean(x^2, -1) + eps) computed in float32 (float64 for float64 x); returns that dtype.
torch::Tensor rms_normalize(const torch::Tensor& x, double eps);

struct GemmaRmsNormOptions {
  explicit GemmaRmsNormOptions(int64_t dim) : dim_(dim) {}
  TORCH_ARG(int64_t, dim);  // normalised width
  TORCH_ARG(double, eps) = 1e-6;
  TORCH_ARG(int64_t, cond_dim) = 0;  // > 0: adaptive, parameters `dense.{weight,bias}` [3 dim, cond_dim]
};

// The result of a norm: y in the input dtype and, for the adaptive norm, the residual gate
// [B, 1, dim] (undefined for the plain norm).
struct NormOutput {
  torch::Tensor y;
  torch::Tensor gate;
};

class GemmaRmsNormImpl : public torch::nn::Module {
 public:
  explicit GemmaRmsNormImpl(const GemmaRmsNormOptions& options);

  // x [B, T, dim]; cond [B, cond_dim] for the adaptive norm (required then, ignored otherwise).
  // Throws fibertune::Error if an adaptive norm gets no cond or a cond of the wrong width.
  NormOutput forward(const torch::Tensor& x, const torch::Tensor& cond = {});

  bool adaptive() const { return options.cond_dim() > 0; }

  GemmaRmsNormOptions options;
  torch::Tensor weight;              // [dim], plain norm only
  torch::nn::Linear dense{nullptr};  // adaptive norm only
};
TORCH_MODULE(GemmaRmsNorm);

// A residual update x + f * gate (gate undefined: x + f). ref: openpi gemma.py _gated_residual
torch::Tensor gated_residual(const torch::Tensor& x, const torch::Tensor& f, const torch::Tensor& gate);

}  // namespace fibertune::nn
