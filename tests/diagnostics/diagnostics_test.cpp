#include <gtest/gtest.h>

#include "core/error.h"
#include "diagnostics/cross_fit.h"
#include "diagnostics/similarity.h"

namespace fibertune {
namespace {

const auto kF64 = torch::TensorOptions().dtype(torch::kDouble);

TEST(LinearCka, IdentityInvariancesAndIndependence) {
  torch::manual_seed(0);
  const auto x = torch::randn({200, 10}, kF64);
  EXPECT_NEAR(linear_cka(x, x), 1.0, 1e-12);
  const auto q = std::get<0>(torch::linalg_qr(torch::randn({10, 10}, kF64)));
  EXPECT_NEAR(linear_cka(x, torch::mm(x, q) * 3.0 + 2.0), 1.0, 1e-12);  // orthogonal, scale, shift
  EXPECT_LT(linear_cka(x, torch::randn({200, 10}, kF64)), 0.15);
  EXPECT_EQ(linear_cka(x, torch::ones({200, 4}, kF64)), 0.0);  // no variance
  // The sample (Gram) form and the feature form agree.
  const auto wide = torch::randn({6, 40}, kF64), other = torch::randn({6, 30}, kF64);
  const auto wc = wide - wide.mean(0, true), oc = other - other.mean(0, true);
  const double feature_form =
      torch::mm(wc.t(), oc).pow(2).sum().item<double>() /
      (torch::mm(wc.t(), wc).norm().item<double>() * torch::mm(oc.t(), oc).norm().item<double>());
  EXPECT_NEAR(linear_cka(wide, other), feature_form, 1e-12);
  EXPECT_THROW(linear_cka(x, torch::randn({199, 3}, kF64)), Error);
}

TEST(ParticipationRatio, IsotropicRankOneAndEigenvalueDefinition) {
  torch::manual_seed(1);
  auto x = torch::randn({500, 8}, kF64);
  x = x - x.mean(0, true);
  const auto [l, v] = torch::linalg_eigh(torch::mm(x.t(), x));
  const auto white = torch::mm(x, torch::mm(v * l.rsqrt(), v.t()));
  EXPECT_NEAR(participation_ratio(white), 8.0, 1e-9);
  EXPECT_NEAR(participation_ratio(torch::mm(torch::randn({50, 1}, kF64), torch::randn({1, 9}, kF64))), 1.0, 1e-9);
  const auto y = torch::randn({30, 12}, kF64) * torch::linspace(0.1, 1, 12, kF64);
  const auto yc = y - y.mean(0, true);
  const auto lambda = torch::linalg_eigvalsh(torch::mm(yc.t(), yc) / 29);
  EXPECT_NEAR(participation_ratio(y), (lambda.sum().pow(2) / lambda.pow(2).sum()).item<double>(), 1e-10);
}

TEST(CrossFitDiagnostics, SeparatesActionAndResidualStructure) {
  // Tokens = an action-driven component along a few feature directions plus teacher-driven
  // structure elsewhere. The filtered residual keeps the teacher structure, and the
  // cross-fit probe predicts the actions on held-out folds.
  torch::manual_seed(2);
  const int64_t n = 64, t = 9, d = 24, k = 3, dt = 8;
  const auto basis = std::get<0>(torch::linalg_qr(torch::randn({d, d}, kF64)));
  const auto action_dirs = basis.slice(1, 0, k).t();        // [k, d]
  const auto teacher_dirs = basis.slice(1, k, k + dt).t();  // [dt, d]
  const auto actions = torch::randn({n, k}, kF64);
  const auto teacher = torch::randn({n, t, dt}, kF64);
  const auto tokens = torch::matmul(actions, action_dirs).unsqueeze(1) * 3.0 + torch::matmul(teacher, teacher_dirs) +
                      0.01 * torch::randn({n, t, d}, kF64);
  const auto diag = compute_diagnostics(tokens, teacher, actions);
  EXPECT_GT(diag.probe_r2, 0.9);
  EXPECT_GT(diag.residual_cka, 0.95);
  EXPECT_GT(diag.residual_cka, diag.full_token_cka);
  EXPECT_GT(diag.residual_effective_rank, 5.0);
  EXPECT_GT(diag.h_shape, 0.0);
  EXPECT_LE(diag.h_shape, 1.0);

  const auto in_sample = compute_diagnostics(tokens, teacher, actions, {.folds = 1});
  EXPECT_GE(in_sample.probe_r2, diag.probe_r2 - 1e-3);
  EXPECT_THROW(compute_diagnostics(tokens, teacher, actions, {.folds = 0}), Error);
  EXPECT_THROW(compute_diagnostics(tokens, teacher.slice(0, 1), actions), Error);
}

TEST(CrossFitDiagnostics, RidgeProbeSolvesLeastSquares) {
  torch::manual_seed(3);
  const auto r = torch::randn({100, 6}, kF64), j = torch::randn({2, 6}, kF64);
  const auto w = fit_ridge_probe(r, torch::mm(r, j.t()), 1e-10);
  EXPECT_LT((w - j).abs().max().item<double>(), 1e-6);
}

TEST(CrossFitDiagnostics, LinearDecodabilitySeparatesClassesAndReportsChance) {
  torch::manual_seed(5);
  const int64_t n = 120;
  const auto labels = torch::arange(n) % 3;  // interleaved, so every fold holds each class
  const auto centres = torch::randn({3, 10}, kF64) * 3;
  const auto x = centres.index_select(0, labels) + torch::randn({n, 10}, kF64) * 0.3;
  const auto d = linear_decodability(x, labels, 4);
  EXPECT_EQ(d.samples, n);
  EXPECT_GT(d.accuracy, 0.95);
  EXPECT_NEAR(d.chance, 1.0 / 3, 1e-12);
  // Features unrelated to the label decode at about chance.
  EXPECT_LT(linear_decodability(torch::randn({n, 10}, kF64), labels, 4).accuracy, 0.6);
  // Rows labelled -1 are left out.
  auto partial = labels.clone();
  partial.slice(0, 0, 30).fill_(-1);
  EXPECT_EQ(linear_decodability(x, partial, 4).samples, 90);
  EXPECT_THROW(linear_decodability(x, labels, 1), Error);
}

TEST(CrossFitDiagnostics, RidgeScaleRelativeIsScaleFreeAbsoluteIsFixed) {
  torch::manual_seed(4);
  const auto r = torch::randn({40, 8}, kF64), a = torch::randn({40, 2}, kF64);
  const double ridge = 0.5;
  // Relative: features scaled by 10 give the same predictions (W scaled by 1/10).
  const auto w = fit_ridge_probe(r, a, ridge, RidgeScale::kRelative);
  const auto w10 = fit_ridge_probe(r * 10, a, ridge, RidgeScale::kRelative);
  EXPECT_LT((w10 * 10 - w).abs().max().item<double>(), 1e-10);
  // Absolute with delta = ridge * tr(S) / d is the relative probe; on scaled features it is not.
  const double delta = ridge * torch::mm(r.t(), r).trace().item<double>() / 8;
  EXPECT_LT((fit_ridge_probe(r, a, delta, RidgeScale::kAbsolute) - w).abs().max().item<double>(), 1e-10);
  EXPECT_GT((fit_ridge_probe(r * 10, a, delta, RidgeScale::kAbsolute) * 10 - w).abs().max().item<double>(), 1e-3);
  EXPECT_THROW(fit_ridge_probe(r, a, -1.0), Error);
}

}  // namespace
}  // namespace fibertune
