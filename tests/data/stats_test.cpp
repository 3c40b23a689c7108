// meta/stats.json: computing, aggregating, reading and writing LeRobot's feature statistics.
#include <gtest/gtest.h>

#include <fstream>

#include "core/error.h"
#include "data/stats.h"
#include "support/test_support.h"

namespace fibertune {
namespace {

using testing::TempDirTest;

TEST(Stats, VectorStatisticsMatchTheirDefinitions) {
  const auto x = torch::arange(1, 102, torch::kDouble).reshape({101, 1}).repeat({1, 2});
  x.select(1, 1).mul_(-1);
  const auto s = compute_stats(x);
  EXPECT_TRUE(torch::allclose(s.min, torch::tensor({1.0, -101.0}, torch::kDouble)));
  EXPECT_TRUE(torch::allclose(s.max, torch::tensor({101.0, -1.0}, torch::kDouble)));
  EXPECT_TRUE(torch::allclose(s.mean, torch::tensor({51.0, -51.0}, torch::kDouble)));
  // Population std of 1..101: sqrt((101^2 - 1) / 12).
  EXPECT_NEAR(s.std[0].item<double>(), std::sqrt((101.0 * 101.0 - 1) / 12), 1e-9);
  EXPECT_EQ(s.count.item<double>(), 101.0);
  // Linear interpolation between order statistics: q01 of 1..101 is 2, q50 is 51, q99 is 100.
  EXPECT_DOUBLE_EQ(s.q01[0].item<double>(), 2.0);
  EXPECT_DOUBLE_EQ(s.q50[0].item<double>(), 51.0);
  EXPECT_DOUBLE_EQ(s.q99[0].item<double>(), 100.0);
  EXPECT_DOUBLE_EQ(s.q99[1].item<double>(), -2.0);
}

TEST(Stats, ImageStatisticsArePerChannel) {
  auto images = torch::zeros({4, 3, 2, 2}, torch::kDouble);
  images.select(1, 1).fill_(0.5);
  images.select(1, 2).fill_(1.0);
  const auto s = compute_stats(images);
  ASSERT_EQ(s.mean.sizes(), torch::IntArrayRef({3, 1, 1}));
  EXPECT_TRUE(torch::allclose(s.mean.flatten(), torch::tensor({0.0, 0.5, 1.0}, torch::kDouble)));
  EXPECT_EQ(s.std.abs().max().item<double>(), 0.0);
  EXPECT_EQ(s.count.item<double>(), 4.0);
}

TEST(Stats, AggregationPoolsMeansAndVariancesExactly) {
  torch::manual_seed(0);
  const auto a = torch::randn({30, 3}, torch::kDouble), b = torch::randn({70, 3}, torch::kDouble) * 2 + 1;
  const auto pooled = aggregate_stats({compute_stats(a), compute_stats(b)});
  const auto whole = compute_stats(torch::cat({a, b}));
  for (const char* name : {"min", "max", "mean", "std", "count"})
    EXPECT_TRUE(torch::allclose(stat_by_name(pooled, name), stat_by_name(whole, name), 1e-12, 1e-12)) << name;
  EXPECT_TRUE(torch::allclose(pooled.q50, 0.3 * compute_stats(a).q50 + 0.7 * compute_stats(b).q50));
}

class StatsFileTest : public TempDirTest {};

TEST_F(StatsFileTest, RoundTripKeepsShapesAndValues) {
  StatsTable table;
  table["action"] = compute_stats(torch::randn({20, 6}, torch::kDouble));
  table["observation.images.front"] = compute_stats(torch::rand({5, 3, 4, 4}, torch::kDouble));
  const auto path = dir_ / "stats.json";
  write_stats_json(path, table);
  const auto back = read_stats_json(path);
  ASSERT_EQ(back.size(), 2u);
  for (const auto& [feature, s] : table)
    for (const auto& name : stat_names()) {
      const auto& got = stat_by_name(back.at(feature), name);
      ASSERT_TRUE(got.defined()) << feature << " " << name;
      EXPECT_EQ(got.sizes(), stat_by_name(s, name).sizes()) << feature << " " << name;
      EXPECT_TRUE(torch::allclose(got, stat_by_name(s, name), 1e-15, 0)) << feature << " " << name;
    }
}

TEST_F(StatsFileTest, BadFilesNameTheFileAndTheEntry) {
  const auto write = [&](const std::string& text) {
    std::ofstream(dir_ / "stats.json") << text;
    return dir_ / "stats.json";
  };
  const auto expect_error = [&](const std::string& text, const std::string& needle) {
    try {
      read_stats_json(write(text));
      ADD_FAILURE() << "no error for " << text;
    } catch (const Error& e) {
      const std::string message = e.what();
      EXPECT_NE(message.find("stats.json"), std::string::npos) << message;
      EXPECT_NE(message.find(needle), std::string::npos) << message;
      EXPECT_EQ(message.find('\n'), std::string::npos) << message;
    }
  };
  expect_error("{\"action\": {\"min\": [1, 2]", "not valid JSON");
  expect_error("{\"action\": {\"min\": [[1, 2], [3]]}}", "'action' min");
  expect_error("{\"action\": {\"max\": [1, \"x\"]}}", "'action' max");
  expect_error("{\"action\": 3}", "'action'");
  EXPECT_THROW(read_stats_json(dir_ / "missing.json"), Error);
}

}  // namespace
}  // namespace fibertune
