// State/action normalisation: LeRobot's formulas, exact inverses, clear errors.
#include <gtest/gtest.h>

#include "core/error.h"
#include "data/normalize.h"

namespace fibertune {
namespace {

const auto kF64 = torch::kDouble;

FeatureStats stats_3d() {
  FeatureStats s;
  s.q01 = torch::tensor({-1.0, 0.0, 2.0}, kF64);
  s.q99 = torch::tensor({1.0, 4.0, 2.0}, kF64);  // the third range has zero width
  s.mean = torch::tensor({0.5, 1.0, -2.0}, kF64);
  s.std = torch::tensor({2.0, 0.5, 1.0}, kF64);
  s.min = torch::tensor({-3.0, -1.0, 0.0}, kF64);
  s.max = torch::tensor({3.0, 1.0, 8.0}, kF64);
  return s;
}

TEST(Normalize, QuantilesMapQ01AndQ99ToMinusOneAndOne) {
  const auto s = stats_3d();
  const auto x = torch::tensor({{-1.0, 0.0, 2.0}, {1.0, 4.0, 2.5}, {3.0, 2.0, 1.0}}, kF64);
  const auto y = normalize(x, s, NormMode::kQuantiles, "action");
  // 2 (x - q01) / (q99 - q01) - 1, eps = 1e-8 standing in for the zero width; no clipping.
  const auto expected =
      torch::tensor({{-1.0, -1.0, -1.0}, {1.0, 1.0, 2 * 0.5 / 1e-8 - 1}, {3.0, 0.0, 2 * -1.0 / 1e-8 - 1}}, kF64);
  EXPECT_TRUE(torch::allclose(y, expected, 1e-12, 1e-6)) << y;
  EXPECT_TRUE(torch::allclose(unnormalize(y, s, NormMode::kQuantiles, "action"), x, 1e-12, 1e-9));
}

TEST(Normalize, MeanStdAndMinMaxAndIdentity) {
  const auto s = stats_3d();
  const auto x = torch::randn({4, 5, 3}, kF64);  // broadcast over leading dims
  const auto z = normalize(x, s, NormMode::kMeanStd, "observation.state");
  EXPECT_TRUE(torch::allclose(z, (x - s.mean) / (s.std + 1e-8)));
  EXPECT_TRUE(torch::allclose(unnormalize(z, s, NormMode::kMeanStd, "observation.state"), x));
  const auto m = normalize(x, s, NormMode::kMinMax, "observation.state");
  EXPECT_TRUE(torch::allclose(m, 2 * (x - s.min) / (s.max - s.min) - 1));
  EXPECT_TRUE(torch::allclose(unnormalize(m, s, NormMode::kMinMax, "observation.state"), x));
  EXPECT_TRUE(normalize(x, {}, NormMode::kIdentity, "x").is_same(x));
}

TEST(Normalize, FloatInputsKeepTheirDtype) {
  const auto x = torch::randn({2, 3});
  EXPECT_EQ(normalize(x, stats_3d(), NormMode::kQuantiles, "a").scalar_type(), torch::kFloat);
}

TEST(Normalize, MissingOrMisSizedStatsNameTheFeature) {
  FeatureStats s = stats_3d();
  s.q99 = torch::Tensor();
  try {
    normalize(torch::zeros({3}, kF64), s, NormMode::kQuantiles, "action");
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("'action'"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("q99"), std::string::npos) << e.what();
  }
  EXPECT_THROW(normalize(torch::zeros({4}, kF64), stats_3d(), NormMode::kMeanStd, "a"), Error);
  EXPECT_THROW(parse_norm_mode("quantile"), Error);
  EXPECT_EQ(parse_norm_mode("MEAN_STD"), NormMode::kMeanStd);
}

TEST(Normalize, PadsTheLastDimensionWithZeros) {
  const auto x = torch::ones({2, 7});
  const auto p = pad_last_dim(x, 32, "action");
  ASSERT_EQ(p.sizes(), torch::IntArrayRef({2, 32}));
  EXPECT_EQ(p.slice(1, 0, 7).sum().item<double>(), 14.0);
  EXPECT_EQ(p.slice(1, 7).abs().sum().item<double>(), 0.0);
  EXPECT_THROW(pad_last_dim(torch::ones({33}), 32, "action"), Error);
}

TEST(Normalizer, LooksUpFeaturesByName) {
  Normalizer n;
  n.add("action", NormMode::kQuantiles, stats_3d());
  EXPECT_TRUE(n.has("action"));
  const auto x = torch::tensor({0.0, 2.0, 2.0}, kF64);
  EXPECT_TRUE(torch::allclose(n.unnormalize("action", n.normalize("action", x)), x));
  EXPECT_THROW(n.normalize("observation.state", x), Error);
}

}  // namespace
}  // namespace fibertune
