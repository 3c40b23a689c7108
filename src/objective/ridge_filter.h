// The probe's ridge filter (Eq. 5, Appendix A.1):
//   P = W^T (W W^T + eta I_k)^-1 W,   R_pf = R (I - P).
// P is d x d but never formed on the hot path: R (I - P) = R - ((R W^T) M) W with the k x k
// M = (W W^T + eta I)^-1, O(N d k) instead of O(N d^2). The filter is a constant for the
// policy update: W and M are detached, gradients flow to R only.
#pragma once

#include <torch/torch.h>

namespace fibertune {

inline constexpr double kDefaultRidgeEta = 1e-4;

// X = (L L^T)^-1 B for a lower Cholesky factor L, by two triangular solves: unlike
// torch::cholesky_solve nothing reads an error flag back from the device.
torch::Tensor cholesky_solve_unchecked(const torch::Tensor& l, const torch::Tensor& b);

class RidgeFilter {
 public:
  RidgeFilter() = default;
  // W [k, d]. M is solved in float64 (k x k, negligible cost) for conditioning and stored in
  // W's dtype.
  RidgeFilter(const torch::Tensor& probe_weight, double eta = kDefaultRidgeEta);

  // R [..., d] -> R (I - P) [..., d]; differentiable in R.
  torch::Tensor residual(const torch::Tensor& tokens) const;

  // R P [..., d]: the action-predictive component the filter removes.
  torch::Tensor projection(const torch::Tensor& tokens) const;

  // The explicit d x d matrix P (tests, dumps and the literal reference only).
  torch::Tensor explicit_matrix() const;

  const torch::Tensor& weight() const { return w_; }
  double eta() const { return eta_; }

 private:
  torch::Tensor w_;  // [k, d]
  torch::Tensor m_;  // [k, k]
  double eta_ = kDefaultRidgeEta;
};

}  // namespace fibertune
