#include "diagnostics/similarity.h"

#include "core/error.h"

namespace fibertune {
namespace {

torch::Tensor centred(const torch::Tensor& x, const char* what) {
  check(x.dim() == 2, what, ": expected samples [N, D], got ", x.sizes());
  check(x.size(0) >= 2, what, ": needs at least 2 samples, got ", x.size(0));
  return x - x.mean(0, true);
}

// ||A^T B||_F^2 for centred A [N, p], B [N, q], in the cheaper of two equivalent forms:
// the feature form costs N p q, the sample form <A A^T, B B^T>_F costs N^2 (p + q).
double cross_energy(const torch::Tensor& a, const torch::Tensor& b) {
  const double n = static_cast<double>(a.size(0));
  const double p = static_cast<double>(a.size(1)), q = static_cast<double>(b.size(1));
  if (n * p * q <= n * n * (p + q)) return torch::mm(a.t(), b).pow(2).sum().item<double>();
  return (torch::mm(a, a.t()) * torch::mm(b, b.t())).sum().item<double>();
}

}  // namespace

double linear_cka(const torch::Tensor& x_in, const torch::Tensor& y_in) {
  torch::NoGradGuard no_grad;
  const auto x = centred(x_in, "linear CKA (first space)");
  const auto y = centred(y_in, "linear CKA (second space)");
  check(x.size(0) == y.size(0), "linear CKA: sample counts differ (", x.size(0), " vs ", y.size(0), ")");
  const double xy = cross_energy(x, y);
  const double xx = std::sqrt(cross_energy(x, x));
  const double yy = std::sqrt(cross_energy(y, y));
  if (xx <= 0 || yy <= 0) return 0;
  return xy / (xx * yy);
}

double participation_ratio(const torch::Tensor& x_in) {
  torch::NoGradGuard no_grad;
  const auto x = centred(x_in, "participation ratio");
  // The 1/(N-1) scale of the covariance cancels in the ratio.
  const double trace = x.pow(2).sum().item<double>();
  const double frobenius_sq = cross_energy(x, x);
  if (frobenius_sq <= 0) return 0;
  return trace * trace / frobenius_sq;
}

}  // namespace fibertune
