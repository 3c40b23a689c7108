#include "objective/ridge_filter.h"

#include "core/error.h"

namespace fibertune {

torch::Tensor cholesky_solve_unchecked(const torch::Tensor& l, const torch::Tensor& b) {
  const auto y = torch::linalg_solve_triangular(l, b, /*upper=*/false);
  return torch::linalg_solve_triangular(l.transpose(-2, -1), y, /*upper=*/true);
}

RidgeFilter::RidgeFilter(const torch::Tensor& probe_weight, double eta) : eta_(eta) {
  check(probe_weight.dim() == 2, "probe weight W: expected [k, d], got ", probe_weight.sizes());
  check(eta > 0, "ridge eta must be positive, got ", eta);
  torch::NoGradGuard no_grad;
  w_ = probe_weight.detach();
  const auto w64 = w_.to(torch::kDouble);
  const auto gram = torch::mm(w64, w64.t()) + eta * torch::eye(w64.size(0), w64.options());
  // M = (W W^T + eta I)^-1 through its Cholesky factor L and two triangular solves: W W^T + eta I
  // is positive definite for eta > 0, so no error check (which would wait for the device) is
  // needed.
  const auto l = std::get<0>(torch::linalg_cholesky_ex(gram, false, false));
  m_ = cholesky_solve_unchecked(l, torch::eye(w64.size(0), w64.options())).to(w_.scalar_type());
}

torch::Tensor RidgeFilter::projection(const torch::Tensor& tokens) const {
  check(w_.defined(), "ridge filter used before the probe produced weights");
  check(tokens.size(-1) == w_.size(1), "tokens: feature size ", tokens.size(-1),
        " does not match the probe's d = ", w_.size(1));
  // ((R W^T) M) W, batched over the leading dimensions.
  return torch::matmul(torch::matmul(torch::matmul(tokens, w_.t()), m_), w_);
}

torch::Tensor RidgeFilter::residual(const torch::Tensor& tokens) const { return tokens - projection(tokens); }

torch::Tensor RidgeFilter::explicit_matrix() const {
  torch::NoGradGuard no_grad;
  return torch::mm(torch::mm(w_.t(), m_), w_);
}

}  // namespace fibertune
