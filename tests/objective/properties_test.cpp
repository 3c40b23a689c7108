// Mathematical properties of the filter, the rank prior and the alignment (Section 3).
#include <gtest/gtest.h>

#include "core/error.h"

#include "objective/alignment.h"
#include "objective/objective.h"
#include "objective/spectral_entropy.h"
#include "objective/token_pairing.h"

namespace fibertune {
namespace {

const auto kF64 = torch::TensorOptions().dtype(torch::kDouble);

TEST(RidgeFilter, ExplicitMatrixIsSymmetricAndMatchesFactoredResidual) {
  torch::manual_seed(1);
  const RidgeFilter filter(torch::randn({7, 32}, kF64));
  const auto p = filter.explicit_matrix();
  EXPECT_LT((p - p.t()).abs().max().item<double>(), 1e-12);
  const auto r = torch::randn({4, 9, 32}, kF64);
  const auto literal = torch::matmul(r, torch::eye(32, kF64) - p);
  EXPECT_LT((filter.residual(r) - literal).abs().max().item<double>(), 1e-12);
}

TEST(RidgeFilter, SuppressesProbeRowsUpToEta) {
  // For W with singular values s_i, the filtered rows keep eta / (s_i^2 + eta) of their
  // energy along each singular direction: with s ~ 1 and eta = 1e-4 that is ~1e-4.
  torch::manual_seed(2);
  const auto w = std::get<0>(torch::linalg_qr(torch::randn({32, 5}, kF64))).t().contiguous();  // s_i = 1
  const RidgeFilter filter(w, 1e-4);
  const auto kept = filter.residual(w).norm() / w.norm();
  EXPECT_NEAR(kept.item<double>(), 1e-4 / (1 + 1e-4), 1e-10);
  // Directions orthogonal to the row space pass unchanged.
  auto v = torch::randn({32}, kF64);
  v = v - torch::mv(w.t(), torch::mv(w, v));
  EXPECT_LT((filter.residual(v.unsqueeze(0)) - v).abs().max().item<double>(), 1e-12);
}

TEST(RidgeFilter, RejectsMismatchedWidth) {
  const RidgeFilter filter(torch::randn({3, 8}, kF64));
  EXPECT_THROW(filter.residual(torch::randn({2, 4, 9}, kF64)), Error);
}

torch::Tensor whitened(int64_t n, int64_t d) {
  // Samples whose covariance is exactly proportional to I_d.
  auto x = torch::randn({n, d}, kF64);
  x = x - x.mean(0, true);
  const auto [values, vectors] = torch::linalg_eigh(torch::mm(x.t(), x));
  return torch::mm(x, torch::mm(vectors * values.rsqrt(), vectors.t()));
}

TEST(SpectralEntropy, IsotropicIsOneAndRankOneIsZero) {
  torch::manual_seed(3);
  EXPECT_NEAR(spectral_entropy(whitened(50, 8)).item<double>(), 1.0, 1e-12);  // K = d
  const auto u = torch::randn({40, 1}, kF64), v = torch::randn({1, 12}, kF64);
  EXPECT_NEAR(spectral_entropy(torch::mm(u, v)).item<double>(), 0.0, 1e-6);
}

TEST(SpectralEntropy, StaysInUnitIntervalAndIsScaleInvariant) {
  torch::manual_seed(4);
  for (int trial = 0; trial < 20; ++trial) {
    const int64_t n = 3 + trial, d = 2 + (trial * 7) % 19;
    const auto x = torch::randn({n, d}, kF64) * torch::rand({d}, kF64).pow(4);
    const double h = spectral_entropy(x).item<double>();
    EXPECT_GE(h, 0.0);
    EXPECT_LE(h, 1.0 + 1e-12);
    EXPECT_NEAR(spectral_entropy(x * 123.0).item<double>(), h, 1e-10);
  }
}

TEST(SpectralEntropy, GramAndCovarianceFormsAgreeAcrossTheBoundary) {
  // N <= d uses the Gram matrix, N > d the covariance; both must give the literal value.
  torch::manual_seed(5);
  for (int64_t n : {9, 10, 11}) {
    const auto x = torch::randn({n, 10}, kF64) * torch::linspace(0.1, 2, 10, kF64);
    const auto xc = x - x.mean(0, true);
    const auto lambda = torch::linalg_eigvalsh(torch::mm(xc.t(), xc) / (n - 1)).clamp_min(0);
    const auto p = lambda / lambda.sum();
    const auto terms = torch::where(p > 0, p * p.clamp_min(1e-300).log(), torch::zeros_like(p));
    const double literal = -terms.sum().item<double>() / std::log(std::min<double>(n - 1, 10));
    EXPECT_NEAR(spectral_entropy(x).item<double>(), literal, 1e-12) << "N = " << n;
  }
}

TEST(SpectralEntropy, Float32MatchesFloat64) {
  torch::manual_seed(6);
  const auto x = torch::randn({64, 48}, kF64) * torch::linspace(0.01, 1, 48, kF64);
  const auto x32 = x.to(torch::kFloat).requires_grad_(true);
  const auto x64 = x.clone().requires_grad_(true);
  const auto h32 = spectral_entropy(x32), h64 = spectral_entropy(x64);
  h32.backward();
  h64.backward();
  EXPECT_NEAR(h32.item<double>(), h64.item<double>(), 1e-5);
  const auto g64 = x64.grad();
  EXPECT_LT((x32.grad().to(torch::kDouble) - g64).abs().max().item<double>() / g64.abs().max().item<double>(), 1e-3);
}

TEST(SpectralEntropy, ZeroInputHasZeroEntropyAndGradient) {
  const auto x = torch::zeros({6, 4}, kF64).requires_grad_(true);
  const auto h = spectral_entropy(x);
  h.backward();
  EXPECT_EQ(h.item<double>(), 0.0);
  EXPECT_EQ(x.grad().abs().max().item<double>(), 0.0);
}

TEST(SpectralEntropy, RejectsTooFewSamples) {
  EXPECT_THROW(spectral_entropy(torch::randn({2, 5}, kF64)), Error);  // K = 1
  EXPECT_THROW(spectral_entropy(torch::randn({5, 1}, kF64)), Error);  // d = 1
  EXPECT_THROW(spectral_entropy(torch::randn({5}, kF64)), Error);
}

TEST(Alignment, InvariantToRescalingTokensAndIdealWhenStudentMatchesTeacher) {
  torch::manual_seed(8);
  FixedAdapter g(FixedAdapterOptions(16, 6).hidden(20).seed(1));
  g->to(torch::kDouble);
  const auto r = torch::randn({2, 9, 16}, kF64);
  const auto teacher = prepare_teacher(torch::randn({2, 9, 6}, kF64));
  const double l1 = alignment_loss(g->forward(r), teacher).item<double>();
  // LayerNorm opens g, so L_align depends on R only through its direction; LayerNorm's
  // eps = 1e-5 against unit-variance tokens leaves a relative effect of order 1e-5.
  EXPECT_NEAR(alignment_loss(g->forward(r * 37.0), teacher).item<double>(), l1, 1e-5 * std::abs(l1));
  const auto z = torch::randn({2, 9, 6}, kF64);
  EXPECT_NEAR(alignment_loss(z * 3.0 + 1.0, prepare_teacher(z)).item<double>(), -1.0, 1e-12);
}

TEST(Alignment, CentringRemovesTheSharedTokenDirection) {
  const auto z = torch::randn({2, 5, 4}, kF64);
  const auto c = centre_tokens(z + torch::randn({2, 1, 4}, kF64));
  EXPECT_LT(c.mean(1).abs().max().item<double>(), 1e-12);
  EXPECT_LT((c - centre_tokens(z)).abs().max().item<double>(), 1e-12);
}

TEST(FixedAdapter, SeededFrozenAndGradientPassesThrough) {
  FixedAdapter a(FixedAdapterOptions(8, 4).hidden(16).seed(11));
  FixedAdapter b(FixedAdapterOptions(8, 4).hidden(16).seed(11));
  FixedAdapter c(FixedAdapterOptions(8, 4).hidden(16).seed(12));
  EXPECT_TRUE(torch::equal(a->fc2->weight, b->fc2->weight));
  EXPECT_FALSE(torch::equal(a->fc2->weight, c->fc2->weight));
  const double bound = 1.0 / std::sqrt(8.0);
  EXPECT_LE(a->fc1->weight.abs().max().item<double>(), bound);
  const auto x = torch::randn({2, 3, 8}).requires_grad_(true);
  a->forward(x).sum().backward();
  EXPECT_TRUE(x.grad().defined());
  for (const auto& p : a->parameters()) {
    EXPECT_FALSE(p.requires_grad());
    EXPECT_FALSE(p.grad().defined());
  }
}

TEST(TokenPairing, IdentityResampleAndErrors) {
  const auto z = torch::randn({2, 16, 3});
  EXPECT_TRUE(pair_teacher_tokens(z, 16).is_same(z));
  // A constant grid stays constant under bilinear resampling; a 4x4 grid resampled to 2x2
  // averages 2x2 blocks (align_corners = false, exact halving).
  const auto constant = torch::ones({1, 16, 2}) * 5;
  EXPECT_TRUE(torch::allclose(pair_teacher_tokens(constant, 64), torch::ones({1, 64, 2}) * 5));
  const auto grid = torch::arange(16, torch::kFloat).reshape({1, 16, 1});
  const auto half = pair_teacher_tokens(grid, 4).flatten();
  EXPECT_TRUE(torch::allclose(half, torch::tensor({2.5f, 4.5f, 10.5f, 12.5f})));
  EXPECT_THROW(pair_teacher_tokens(z, 15), Error);
  EXPECT_THROW(pair_teacher_tokens(torch::randn({1, 15, 3}), 16), Error);
}

}  // namespace
}  // namespace fibertune
