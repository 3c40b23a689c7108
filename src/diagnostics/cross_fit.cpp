#include "diagnostics/cross_fit.h"

#include "core/error.h"
#include "diagnostics/similarity.h"
#include "objective/ridge_filter.h"
#include "objective/spectral_entropy.h"

namespace fibertune {

torch::Tensor fit_ridge_probe(const torch::Tensor& pooled, const torch::Tensor& targets, double ridge,
                              RidgeScale scale) {
  check(ridge >= 0, "diagnostics: the probe ridge must be >= 0, got ", ridge);
  const auto r = pooled.to(torch::kDouble);
  const auto a = targets.to(torch::kDouble);
  auto s_rr = torch::mm(r.t(), r);
  const double scaled =
      scale == RidgeScale::kRelative ? ridge * s_rr.trace().item<double>() / static_cast<double>(r.size(1)) : ridge;
  // The floor keeps the Cholesky factorisation defined for rank-deficient features.
  const double delta = std::max(scaled, 1e-12);
  s_rr.diagonal().add_(delta);
  return torch::cholesky_solve(torch::mm(r.t(), a), torch::linalg_cholesky(s_rr)).t().contiguous();
}

Diagnostics compute_diagnostics(const torch::Tensor& tokens, const torch::Tensor& teacher, const torch::Tensor& actions,
                                const DiagnosticOptions& options) {
  torch::NoGradGuard no_grad;
  check(tokens.dim() == 3, "diagnostics: tokens must be [N, T, d], got ", tokens.sizes());
  check(teacher.dim() == 3 && teacher.size(0) == tokens.size(0) && teacher.size(1) == tokens.size(1),
        "diagnostics: teacher must be [", tokens.size(0), ", ", tokens.size(1), ", d_t], got ", teacher.sizes());
  check(actions.dim() == 2 && actions.size(0) == tokens.size(0), "diagnostics: actions must be [", tokens.size(0),
        ", k], got ", actions.sizes());
  const int64_t n = tokens.size(0), t = tokens.size(1), d = tokens.size(2);
  check(options.folds >= 1 && options.folds <= n, "diagnostics: folds must be in [1, N = ", n, "], got ",
        options.folds);

  const auto pooled = tokens.mean(1);
  auto residual = torch::empty_like(tokens);
  auto predicted = torch::empty(actions.sizes(), actions.options().dtype(torch::kDouble));
  for (int64_t f = 0; f < options.folds; ++f) {
    const int64_t begin = f * n / options.folds, end = (f + 1) * n / options.folds;
    torch::Tensor w;
    if (options.folds == 1) {
      w = fit_ridge_probe(pooled, actions, options.ridge, options.ridge_scale);
    } else {
      const auto train = torch::cat({torch::arange(0, begin), torch::arange(end, n)}).to(tokens.device());
      w = fit_ridge_probe(pooled.index_select(0, train), actions.index_select(0, train), options.ridge,
                          options.ridge_scale);
    }
    const auto held = tokens.slice(0, begin, end);
    residual.slice(0, begin, end).copy_(RidgeFilter(w.to(tokens.scalar_type()), options.eta).residual(held));
    predicted.slice(0, begin, end).copy_(torch::mm(pooled.slice(0, begin, end).to(torch::kDouble), w.t()));
  }

  const auto a = actions.to(torch::kDouble);
  const double ss_res = (a - predicted).pow(2).sum().item<double>();
  const double ss_tot = (a - a.mean(0, true)).pow(2).sum().item<double>();

  const auto residual_samples = residual.reshape({n * t, d});
  const auto token_samples = tokens.reshape({n * t, d});
  const auto teacher_samples = teacher.reshape({n * t, teacher.size(2)});
  Diagnostics out;
  out.residual_cka = linear_cka(residual_samples, teacher_samples);
  out.residual_effective_rank = participation_ratio(residual_samples);
  out.full_token_cka = linear_cka(token_samples, teacher_samples);
  out.full_token_effective_rank = participation_ratio(token_samples);
  out.h_shape = spectral_entropy_of(covariance_spectrum(residual_samples), spectrum_size(n * t, d));
  out.probe_r2 = ss_tot > 0 ? 1.0 - ss_res / ss_tot : 0.0;
  return out;
}

Decodability linear_decodability(const torch::Tensor& features, const torch::Tensor& labels, int64_t folds,
                                 double ridge, RidgeScale scale) {
  torch::NoGradGuard no_grad;
  check(features.dim() == 2 && labels.dim() == 1 && labels.size(0) == features.size(0),
        "decodability: features must be [N, d] and labels [N], got ", features.sizes(), " and ", labels.sizes());
  const auto keep = labels.ge(0);
  const auto x = features.index({keep}).to(torch::kDouble);
  const auto y = labels.index({keep}).to(torch::kLong);
  const int64_t n = x.size(0);
  check(folds >= 2 && folds <= n, "decodability: folds must be in [2, N = ", n, "], got ", folds);
  const int64_t classes = y.max().item<int64_t>() + 1;
  const auto one_hot = torch::one_hot(y, classes).to(torch::kDouble);
  int64_t correct = 0;
  for (int64_t f = 0; f < folds; ++f) {
    const int64_t begin = f * n / folds, end = (f + 1) * n / folds;
    const auto train = torch::cat({torch::arange(0, begin), torch::arange(end, n)});
    const auto xt = x.index_select(0, train), yt = one_hot.index_select(0, train);
    // Centring stands in for a bias: the class scores are then offsets from the mean.
    const auto mx = xt.mean(0, true), my = yt.mean(0, true);
    const auto w = fit_ridge_probe(xt - mx, yt - my, ridge, scale);  // [C, d]
    const auto scores = torch::mm(x.slice(0, begin, end) - mx, w.t()) + my;
    correct += scores.argmax(1).eq(y.slice(0, begin, end)).sum().item<int64_t>();
  }
  Decodability out;
  out.samples = n;
  out.accuracy = static_cast<double>(correct) / static_cast<double>(n);
  out.chance = torch::bincount(y).max().item<double>() / static_cast<double>(n);
  return out;
}

}  // namespace fibertune
