#include "nn/rms_norm.h"

#include "core/error.h"
#include "core/shape_text.h"

namespace fibertune::nn {

torch::Tensor rms_normalize(const torch::Tensor& x, double eps) {
  // float32 for every reduced precision; float64 stays float64 (reference checks).
  const auto x32 = x.scalar_type() == torch::kDouble ? x : x.to(torch::kFloat);
  return x32 * torch::rsqrt(x32.pow(2).mean(-1, /*keepdim=*/true) + eps);
}

GemmaRmsNormImpl::GemmaRmsNormImpl(const GemmaRmsNormOptions& options_) : options(options_) {
  check(options.dim() > 0, "GemmaRmsNorm: dim must be positive, got ", options.dim());
  if (adaptive()) {
    dense = register_module("dense", torch::nn::Linear(options.cond_dim(), 3 * options.dim()));
    torch::NoGradGuard no_grad;
    dense->weight.zero_();
    dense->bias.zero_();
  } else {
    weight = register_parameter("weight", torch::zeros({options.dim()}));
  }
}

NormOutput GemmaRmsNormImpl::forward(const torch::Tensor& x, const torch::Tensor& cond) {
  check(x.size(-1) == options.dim(), "GemmaRmsNorm: input width ", x.size(-1), " != ", options.dim());
  const auto normed = rms_normalize(x, options.eps());  // float32 (float64 for float64 input)
  const auto acc = normed.scalar_type();
  if (!adaptive()) {
    return {(normed * (1.0 + weight.to(acc))).to(x.scalar_type()), {}};
  }
  check(cond.defined() && cond.dim() == 2 && cond.size(1) == options.cond_dim(),
        "adaRMSNorm: conditioning must be [B, ", options.cond_dim(), "], got ",
        cond.defined() ? shape_text(cond.sizes()) : std::string("none"));
  // [B, 3 dim] -> scale, shift, gate in this order, each [B, 1, dim]. ref: LeRobot pi_gemma.py
  const auto mod = dense(cond.to(dense->weight.scalar_type())).unsqueeze(1);
  const auto parts = mod.chunk(3, -1);
  auto y = normed * (1.0 + parts[0].to(acc)) + parts[1].to(acc);
  return {y.to(x.scalar_type()), parts[2].to(x.scalar_type())};
}

torch::Tensor gated_residual(const torch::Tensor& x, const torch::Tensor& f, const torch::Tensor& gate) {
  if (!gate.defined()) return x + f;
  return x + f * gate;
}

}  // namespace fibertune::nn
