#include "objective/spectral_entropy.h"

#include <cmath>

#include "core/error.h"
#include "nn/linalg.h"

namespace fibertune {
namespace {

// The Gram form X X^T is the smaller matrix when there are fewer samples than features.
bool use_gram_form(const torch::Tensor& x) { return x.size(0) <= x.size(1); }

struct EntropyParts {
  torch::Tensor h;           // 0-dim
  torch::Tensor dh_dlambda;  // [m]
};

// H and dH/dlambda from ascending eigenvalues (any sign), following the header's formulas.
EntropyParts entropy_from_eigenvalues(const torch::Tensor& eigenvalues, int64_t k) {
  const auto lambda = eigenvalues.clamp_min(0);
  // An all-zero spectrum gives p = 0 everywhere, hence H = 0 and g = 0, without a host sync.
  const auto sum = lambda.sum();
  const auto total = torch::where(sum > 0, sum, torch::ones_like(sum));
  const double log_k = std::log(static_cast<double>(k));
  const auto p = lambda / total;
  const auto positive = p > 0;
  const auto log_p = torch::where(positive, p, torch::ones_like(p)).log();  // 0 log 0 = 0
  const auto h = -(p * log_p).sum() / log_k;
  const auto g = torch::where(positive, -(log_p + h * log_k) / (total * log_k), torch::zeros_like(p));
  return {h, g};
}

class SpectralEntropyFunction : public torch::autograd::Function<SpectralEntropyFunction> {
 public:
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& samples) {
    const int64_t n = samples.size(0), d = samples.size(1);
    const auto x = samples - samples.mean(0, /*keepdim=*/true);
    const bool gram = use_gram_form(x);
    const auto eig = gram_eigh(x, gram, 1.0 / static_cast<double>(n - 1));
    auto parts = entropy_from_eigenvalues(eig.values, spectrum_size(n, d));
    ctx->save_for_backward({x, eig.vectors, parts.dh_dlambda});
    ctx->saved_data["gram"] = gram;
    return parts.h;
  }

  static torch::autograd::tensor_list backward(torch::autograd::AutogradContext* ctx,
                                               torch::autograd::tensor_list grad_outputs) {
    const auto saved = ctx->get_saved_variables();
    const auto& x = saved[0];
    const auto& vectors = saved[1];
    const auto& g = saved[2];
    const bool gram = ctx->saved_data["gram"].toBool();
    const double scale = 2.0 / static_cast<double>(x.size(0) - 1);
    // dH/dS = V diag(g) V^T for S = X^T X/(N-1) (or U diag(g) U^T for S = X X^T/(N-1)).
    const auto dh_ds = weighted_outer(vectors, g);
    auto grad = gram ? torch::mm(dh_ds, x) : torch::mm(x, dh_ds);
    // Backward of the centring: remove the column mean (zero up to round-off).
    grad = grad - grad.mean(0, /*keepdim=*/true);
    return {grad * (scale * grad_outputs[0])};
  }
};

void check_samples(const torch::Tensor& samples) {
  check(samples.dim() == 2, "rank prior: expected samples [N, d], got ", samples.sizes());
  const int64_t k = spectrum_size(samples.size(0), samples.size(1));
  check(k >= 2, "rank prior: needs K = min(N - 1, d) >= 2, got N = ", samples.size(0), ", d = ", samples.size(1));
}

}  // namespace

int64_t spectrum_size(int64_t samples, int64_t features) { return std::min(samples - 1, features); }

torch::Tensor spectral_entropy(const torch::Tensor& samples) {
  check_samples(samples);
  return SpectralEntropyFunction::apply(samples);
}

torch::Tensor covariance_spectrum(const torch::Tensor& samples) {
  check(samples.dim() == 2, "covariance spectrum: expected samples [N, d], got ", samples.sizes());
  check(samples.size(0) >= 2, "covariance spectrum: needs N >= 2 samples, got ", samples.size(0));
  torch::NoGradGuard no_grad;
  const auto x = samples - samples.mean(0, /*keepdim=*/true);
  return gram_eigvalsh(x, use_gram_form(x), 1.0 / static_cast<double>(x.size(0) - 1)).clamp_min(0);
}

double spectral_entropy_of(const torch::Tensor& eigenvalues, int64_t k) {
  check(k >= 2, "spectral entropy: needs K >= 2, got ", k);
  torch::NoGradGuard no_grad;
  return entropy_from_eigenvalues(eigenvalues, k).h.item<double>();
}

}  // namespace fibertune
