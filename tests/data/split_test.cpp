// Episode-level splits: disjoint, complete, deterministic, nested in the fraction; explicit
// lists checked against the dataset; the episode-list notation.
#include <gtest/gtest.h>

#include <algorithm>
#include <functional>

#include "core/error.h"
#include "data/split.h"
#include "support/test_support.h"

namespace fibertune {
namespace {

using testing::error_of;

std::vector<EpisodeRange> table(int64_t n, int64_t first = 0) {
  std::vector<EpisodeRange> t;
  for (int64_t e = 0; e < n; ++e) t.push_back({first + e, 10 * e, 10 * e + 3 + e % 4});
  return t;
}

SplitOptions fraction(double f, uint64_t seed = 0) {
  SplitOptions o;
  o.validation_fraction = f;
  o.seed = seed;
  return o;
}

SplitOptions lists(std::vector<int64_t> train, std::vector<int64_t> validation) {
  SplitOptions o;
  o.train_episodes = std::move(train);
  o.validation_episodes = std::move(validation);
  return o;
}

SplitOptions both_kinds() {
  auto o = lists({}, {11});
  o.validation_fraction = 0.2;
  return o;
}

TEST(Split, FractionIsDisjointCompleteAndDeterministic) {
  const auto t = table(40, 5);
  const auto s = split_episodes(t, fraction(0.2, 7));
  EXPECT_EQ(s.validation.size(), 8u);
  EXPECT_EQ(s.train.size(), 32u);
  EXPECT_TRUE(std::is_sorted(s.train.begin(), s.train.end()));
  EXPECT_TRUE(std::is_sorted(s.validation.begin(), s.validation.end()));
  std::vector<int64_t> all;
  std::merge(s.train.begin(), s.train.end(), s.validation.begin(), s.validation.end(), std::back_inserter(all));
  std::vector<int64_t> expected;
  for (const auto& e : t) expected.push_back(e.episode_index);
  EXPECT_EQ(all, expected);  // disjoint (no repeats in the merge) and complete
  const auto again = split_episodes(t, fraction(0.2, 7));
  EXPECT_EQ(again.train, s.train);
  EXPECT_EQ(again.validation, s.validation);
  EXPECT_NE(split_episodes(t, fraction(0.2, 8)).validation, s.validation);
  // Not just the last episodes: the held-out set is a shuffle.
  EXPECT_NE(s.validation, std::vector<int64_t>(expected.end() - 8, expected.end()));
}

TEST(Split, HeldOutSetsAreNestedInTheFraction) {
  const auto t = table(30);
  std::vector<int64_t> previous;
  for (const double f : {0.05, 0.1, 0.3, 0.5, 0.9}) {
    const auto s = split_episodes(t, fraction(f, 1));
    EXPECT_TRUE(std::includes(s.validation.begin(), s.validation.end(), previous.begin(), previous.end())) << f;
    previous = s.validation;
  }
}

TEST(Split, SmallFractionsStillHoldOutOneAndLeaveOne) {
  EXPECT_EQ(split_episodes(table(5), fraction(0.01)).validation.size(), 1u);
  EXPECT_EQ(split_episodes(table(5), fraction(0.99)).train.size(), 1u);
  EXPECT_EQ(split_episodes(table(5), SplitOptions{}).train.size(), 5u);
  EXPECT_TRUE(split_episodes(table(5), SplitOptions{}).validation.empty());
  EXPECT_EQ(error_of([] { split_episodes(table(1), fraction(0.5)); }),
            "split: validation_fraction 0.5 needs at least 2 episodes, the dataset has 1");
  EXPECT_EQ(error_of([] { split_episodes(table(3), fraction(1.0)); }),
            "split: validation_fraction must be in [0, 1), got 1");
}

TEST(Split, ExplicitListsAreCheckedAndComplemented) {
  const auto t = table(6, 10);  // episodes 10 .. 15
  auto s = split_episodes(t, lists({}, {14, 11}));
  EXPECT_EQ(s.validation, (std::vector<int64_t>{11, 14}));
  EXPECT_EQ(s.train, (std::vector<int64_t>{10, 12, 13, 15}));
  s = split_episodes(t, lists({10, 12}, {}));
  EXPECT_EQ(s.validation, (std::vector<int64_t>{11, 13, 14, 15}));
  s = split_episodes(t, lists({10, 12}, {15}));
  EXPECT_EQ(s.train, (std::vector<int64_t>{10, 12}));
  EXPECT_EQ(s.validation, (std::vector<int64_t>{15}));
  EXPECT_EQ(error_of([&] { split_episodes(t, lists({}, {3})); }),
            "split: validation_episodes names episode 3, which the dataset lacks (6 episodes, indices 10 to 15)");
  EXPECT_EQ(error_of([&] { split_episodes(t, lists({10, 10}, {})); }), "split: train_episodes names episode 10 twice");
  EXPECT_EQ(error_of([&] {
              split_episodes(t, lists({10, 11}, {11}));
            }),
            "split: episode 11 is in both train_episodes and validation_episodes");
  EXPECT_EQ(error_of([&] { split_episodes(t, both_kinds()); }),
            "split: give either validation_fraction or explicit train/validation episode lists, not both");
  EXPECT_EQ(error_of([&] {
              split_episodes(t, lists({}, {10, 11, 12, 13, 14, 15}));
            }),
            "split: no training episode is left");
}

TEST(Split, EpisodeFramesFollowTheTable) {
  const auto t = table(4);  // ranges [0,3) [10,14) [20,25) [30,36)
  EXPECT_EQ(episode_frames(t, {2, 0}), (std::vector<int64_t>{0, 1, 2, 20, 21, 22, 23, 24}));
  EXPECT_EQ(error_of([&] { episode_frames(t, {9}); }), "loader: episode 9 is not in the dataset");
}

TEST(Split, ParsesEpisodeLists) {
  EXPECT_EQ(parse_episode_list("0:3, 7,9:11", "train_episodes"), (std::vector<int64_t>{0, 1, 2, 7, 9, 10}));
  EXPECT_TRUE(parse_episode_list("", "x").empty());
  EXPECT_TRUE(parse_episode_list("  ", "x").empty());
  EXPECT_EQ(error_of([] { parse_episode_list("1,,2", "validation_episodes"); }),
            "validation_episodes: empty item in '1,,2'");
  EXPECT_EQ(error_of([] { parse_episode_list("4:2", "x"); }), "x: range '4:2' is empty (a:b means a, ..., b-1)");
  EXPECT_EQ(error_of([] { parse_episode_list("1,a", "x"); }),
            "x: 'a' is not an episode index (expected e.g. \"0:40,45,47:50\")");
  EXPECT_EQ(error_of([] { parse_episode_list("-1", "x"); }),
            "x: '-1' is not an episode index (expected e.g. \"0:40,45,47:50\")");
  EXPECT_THROW(parse_episode_list("0:100000000000", "x"), Error);
}

}  // namespace
}  // namespace fibertune
