// Float64 finite-difference checks of every term's gradient with respect to the tokens:
// for random directions v, (f(x + e v) - f(x - e v)) / 2e must equal <grad f(x), v>.
#include <gtest/gtest.h>

#include <functional>

#include "objective/alignment.h"
#include "objective/objective.h"
#include "objective/spectral_entropy.h"

namespace fibertune {
namespace {

using ScalarFn = std::function<torch::Tensor(const torch::Tensor&)>;

// Largest relative mismatch between analytic and central-difference directional derivatives.
double directional_error(const ScalarFn& f, const torch::Tensor& x0, int directions = 6, double eps = 1e-6) {
  const auto x = x0.clone().requires_grad_(true);
  const auto grad = torch::autograd::grad({f(x)}, {x})[0];
  double worst = 0;
  torch::NoGradGuard no_grad;
  for (int i = 0; i < directions; ++i) {
    const auto v = torch::randn_like(x0);
    const double analytic = (grad * v).sum().item<double>();
    const double numeric = (f(x0 + eps * v) - f(x0 - eps * v)).item<double>() / (2 * eps);
    worst = std::max(worst, std::abs(analytic - numeric) / std::max(std::abs(numeric), 1e-8));
  }
  return worst;
}

class GradientCheck : public ::testing::Test {
 protected:
  void SetUp() override {
    torch::manual_seed(7);
    const auto f64 = torch::TensorOptions().dtype(torch::kDouble);
    tokens_ = torch::randn({3, 6, 10}, f64);
    teacher_ = prepare_teacher(torch::randn({3, 6, 5}, f64));
    filter_ = RidgeFilter(torch::randn({2, 10}, f64), 1e-4);
    adapter_ = FixedAdapter(FixedAdapterOptions(10, 5).hidden(12).seed(3));
    adapter_->to(torch::kDouble);
  }
  torch::Tensor tokens_, teacher_;
  RidgeFilter filter_;
  FixedAdapter adapter_{nullptr};
};

TEST_F(GradientCheck, ResidualFilter) {
  const auto v = torch::randn_like(tokens_);
  EXPECT_LT(directional_error([&](const auto& x) { return (filter_.residual(x) * v).sum(); }, tokens_), 1e-7);
}

TEST_F(GradientCheck, AlignmentOnResidual) {
  const auto spec = variant_spec(Variant::kResidualAlign);
  EXPECT_LT(directional_error(
                [&](const auto& x) { return aux_losses(x, teacher_, &filter_, adapter_.get(), spec).align; }, tokens_),
            1e-6);
}

TEST_F(GradientCheck, AlignmentOnFullTokens) {
  const auto spec = variant_spec(Variant::kFullTokenAlign);
  EXPECT_LT(directional_error(
                [&](const auto& x) { return aux_losses(x, teacher_, nullptr, adapter_.get(), spec).align; }, tokens_),
            1e-6);
}

TEST_F(GradientCheck, RankPriorGramForm) {
  // N = 8 token samples <= d = 10: the spectrum comes from the N x N Gram matrix.
  const auto x0 = torch::randn({2, 4, 10}, torch::kDouble);
  EXPECT_LT(directional_error([&](const auto& x) { return spectral_entropy(x.reshape({-1, 10})); }, x0), 1e-6);
}

TEST_F(GradientCheck, RankPriorCovarianceForm) {
  // N = 18 > d = 10: the spectrum comes from the d x d covariance.
  EXPECT_LT(directional_error([&](const auto& x) { return spectral_entropy(x.reshape({-1, 10})); }, tokens_), 1e-6);
}

TEST_F(GradientCheck, RankPriorOnResidual) {
  const auto spec = variant_spec(Variant::kResidualRank);
  EXPECT_LT(
      directional_error([&](const auto& x) { return aux_losses(x, teacher_, &filter_, nullptr, spec).rank; }, tokens_),
      1e-6);
}

TEST_F(GradientCheck, WeightedFiberTuneLoss) {
  ObjectiveOptions options;
  options.adapter_hidden = 12;
  const auto spec = variant_spec(Variant::kFiberTune);
  EXPECT_LT(directional_error(
                [&](const auto& x) {
                  const auto l = aux_losses(x, teacher_, &filter_, adapter_.get(), spec);
                  return options.schedule.lambda_align * l.align + options.schedule.lambda_rank * l.rank;
                },
                tokens_),
            1e-6);
}

}  // namespace
}  // namespace fibertune
