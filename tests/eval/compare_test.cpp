// Side-by-side comparison of paired evaluations (eval/compare.h).
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "core/error.h"
#include "eval/compare.h"
#include "eval/wilson.h"

namespace fibertune::eval {
namespace {

// A report over conditions {a, b(held out)} with `n` trials each; `success[c][i]` says whether
// trial i of condition c succeeded (contact and lift are reached whenever success is, and
// contact alone on odd failing trials).
EvalReport make_report(const std::string& name, int n, const std::vector<std::vector<bool>>& success,
                       uint64_t seed = 7) {
  EvalReport r;
  r.policy = name;
  r.env = "test";
  r.options.conditions = {"a", "b"};
  r.options.held_out = {"b"};
  r.options.trials_per_condition = n;
  r.options.seed = seed;
  for (size_t c = 0; c < 2; ++c) {
    for (int i = 0; i < n; ++i) {
      TrialResult t;
      t.condition = r.options.conditions[c];
      t.trial = i;
      t.seed = trial_seed(r.options.seed, t.condition, i);
      if (success[c][i])
        t.first_step = {3, 5, 9};
      else if (i % 2)
        t.first_step.contact = 4;
      r.add(t);
    }
  }
  return r;
}

TEST(Compare, PairedCountsMatchTrialByTrial) {
  const auto base = make_report("base", 4, {{true, false, false, true}, {false, false, false, false}});
  const auto ft = make_report("ft", 4, {{true, true, false, false}, {true, false, false, false}});
  const auto p = paired_counts(base, ft, "success");
  EXPECT_EQ(p.pairs, 8);
  EXPECT_EQ(p.both, 1);
  EXPECT_EQ(p.only_first, 1);
  EXPECT_EQ(p.only_second, 2);
  EXPECT_EQ(p.neither, 4);
  const auto held_out = paired_counts(base, ft, "success", {"b"});
  EXPECT_EQ(held_out.pairs, 4);
  EXPECT_EQ(held_out.only_second, 1);
  // Contact: reached on success and on odd failing trials.
  const auto contact = paired_counts(base, ft, "contact");
  EXPECT_EQ(contact.both + contact.only_first + contact.only_second + contact.neither, 8);
  EXPECT_THROW(paired_counts(base, ft, "grasp"), Error);
}

TEST(Compare, TableHasEveryRowAndCell) {
  const auto base = make_report("base", 4, {{true, false, false, true}, {false, false, false, false}});
  const auto ft = make_report("ft", 4, {{true, true, false, false}, {true, false, false, false}});
  const auto table = comparison_table({base, ft}, {"Baseline", "FiberTune"});
  for (const char* part : {"contact", "lift", "task success", "Baseline", "FiberTune", "ID colours", "held-out"})
    EXPECT_NE(table.find(part), std::string::npos) << part;
  // The held-out success cells of both policies, and the paired line of the success block.
  EXPECT_NE(table.find(format_rate(0, 4)), std::string::npos);
  EXPECT_NE(table.find(format_rate(1, 4)), std::string::npos);
  EXPECT_NE(table.find("paired over 8 trials: both 1, only Baseline 1, only FiberTune 2, neither 4"), std::string::npos)
      << table;
  // 1 of 8 more: far from resolved.
  EXPECT_NE(table.find("FiberTune - Baseline: +12.5 pp"), std::string::npos) << table;
  EXPECT_NE(table.find("no difference resolved"), std::string::npos) << table;
  const auto j = comparison_json({base, ft}, {"Baseline", "FiberTune"});
  EXPECT_EQ(j["paired"]["success"]["only_second"], 2);
  EXPECT_DOUBLE_EQ(j["paired"]["success"]["difference"].get<double>(), 0.125);
  EXPECT_EQ(j["paired"]["success"]["resolved"], false);
  EXPECT_EQ(j["reports"].size(), 2u);
}

TEST(Compare, PairedDifferenceMatchesNewcombesExample) {
  // Newcombe (1998), Stat Med 17:2635, Table II: 36 pairs both, 12 first only, 2 second only,
  // none neither; method 10 gives 0.0569 .. 0.3404 for the first minus the second, so the second minus
  // the first is -0.2 in [-0.3404, -0.0569]. McNemar exact: 2 P(X <= 2), X ~ Bin(14, 1/2).
  const auto d = paired_difference({.pairs = 50, .both = 36, .only_first = 12, .only_second = 2, .neither = 0});
  EXPECT_NEAR(d.difference, -0.2, 1e-12);
  EXPECT_NEAR(d.interval.lo, -0.3404, 5e-5);
  EXPECT_NEAR(d.interval.hi, -0.0569, 5e-5);
  EXPECT_NEAR(d.p_value, 2.0 * (1 + 14 + 91) / 16384, 1e-12);
  EXPECT_TRUE(d.resolved);
  // Swapping the policies mirrors the interval.
  const auto m = paired_difference({.pairs = 50, .both = 36, .only_first = 2, .only_second = 12, .neither = 0});
  EXPECT_NEAR(m.interval.lo, 0.0569, 5e-5);
  EXPECT_NEAR(m.interval.hi, 0.3404, 5e-5);
  // No discordant pairs: no difference, p = 1, an interval around 0.
  const auto same = paired_difference({.pairs = 10, .both = 4, .only_first = 0, .only_second = 0, .neither = 6});
  EXPECT_EQ(same.difference, 0);
  EXPECT_EQ(same.p_value, 1);
  EXPECT_FALSE(same.resolved);
  EXPECT_LT(same.interval.lo, 0);
  EXPECT_GT(same.interval.hi, 0);
  EXPECT_THROW(paired_difference({.pairs = 3, .both = 1}), Error);
}

TEST(Compare, RefusesUnpairedReports) {
  const auto base = make_report("base", 4, {{true, false, false, true}, {false, false, false, false}});
  auto other = make_report("other", 4, {{true, true, false, false}, {true, false, false, false}});
  other.options.seed = 8;
  try {
    comparison_table({base, other}, {"A", "B"});
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("only paired evaluations"), std::string::npos) << e.what();
  }
  EXPECT_THROW(comparison_table({base}, {"A", "B"}), Error);
}

std::vector<PairedOutcome> pairs(int n, bool first, bool second) {
  return std::vector<PairedOutcome>(static_cast<size_t>(n), PairedOutcome{first, second});
}

TEST(Compare, BootstrapIntervalOfCertainAndNullDifferences) {
  const auto always = paired_bootstrap_interval({pairs(12, false, true)});
  EXPECT_DOUBLE_EQ(always.lo, 1);
  EXPECT_DOUBLE_EQ(always.hi, 1);
  const auto never = paired_bootstrap_interval({pairs(12, true, true)});
  EXPECT_DOUBLE_EQ(never.lo, 0);
  EXPECT_DOUBLE_EQ(never.hi, 0);
  // 10 pairs each way: centred on 0, and the same numbers for the same seed.
  auto mixed = pairs(10, false, true);
  const auto other = pairs(10, true, false);
  mixed.insert(mixed.end(), other.begin(), other.end());
  const auto a = paired_bootstrap_interval({mixed}, 4000, 5), b = paired_bootstrap_interval({mixed}, 4000, 5);
  EXPECT_EQ(a.lo, b.lo);
  EXPECT_EQ(a.hi, b.hi);
  EXPECT_LT(a.lo, -0.2);
  EXPECT_GT(a.hi, 0.2);
  EXPECT_THROW(paired_bootstrap_interval({}), Error);
  EXPECT_THROW(paired_bootstrap_interval({mixed}, 4000, 0, 1.0), Error);
}

TEST(Compare, BootstrapRespectsTheSeeds) {
  // One seed gains on every trial, the other on none: the seeds disagree, so the interval spans
  // both (resampled seeds give means 0, 0.5 or 1), while the same 40 pairs as one seed give a
  // narrow interval around 0.5.
  const auto gain = pairs(20, false, true), none = pairs(20, false, false);
  const auto clustered = paired_bootstrap_interval({gain, none});
  EXPECT_DOUBLE_EQ(clustered.lo, 0);
  EXPECT_DOUBLE_EQ(clustered.hi, 1);
  auto flat = gain;
  flat.insert(flat.end(), none.begin(), none.end());
  const auto single = paired_bootstrap_interval({flat});
  EXPECT_GT(single.lo, 0.25);
  EXPECT_LT(single.hi, 0.75);
}

TEST(Compare, PooledReportsCountEverySeedAndStillPair) {
  const auto b7 = make_report("base", 4, {{true, false, false, true}, {false, false, false, false}}, 7);
  const auto b8 = make_report("base", 4, {{true, true, true, false}, {true, false, false, false}}, 8);
  const auto f7 = make_report("ft", 4, {{true, true, false, true}, {false, false, false, false}}, 7);
  const auto f8 = make_report("ft", 4, {{true, true, true, true}, {true, false, false, false}}, 8);
  const auto base = pool_reports({b7, b8}), ft = pool_reports({f7, f8});
  EXPECT_EQ(base.all.trials, 16);
  EXPECT_EQ(base.in_distribution.success, 5);
  EXPECT_EQ(base.held_out.success, 1);
  EXPECT_EQ(base.options.trials_per_condition, 8);
  const auto c = paired_counts(base, ft, "success", {"a"});
  EXPECT_EQ(c.pairs, 8);
  EXPECT_EQ(c.only_second, 2);
  EXPECT_EQ(c.only_first, 0);
  auto other = b8;
  other.options.held_out = {};
  EXPECT_THROW(pool_reports({b7, other}), Error);
}

}  // namespace
}  // namespace fibertune::eval
