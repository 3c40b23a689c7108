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
EvalReport make_report(const std::string& name, int n, const std::vector<std::vector<bool>>& success) {
  EvalReport r;
  r.policy = name;
  r.env = "test";
  r.options.conditions = {"a", "b"};
  r.options.held_out = {"b"};
  r.options.trials_per_condition = n;
  r.options.seed = 7;
  for (size_t c = 0; c < 2; ++c) {
    for (int i = 0; i < n; ++i) {
      TrialResult t;
      t.condition = r.options.conditions[c];
      t.trial = i;
      t.seed = trial_seed(r.options.seed, t.condition, i);
      if (success[c][i]) t.first_step = {3, 5, 9};
      else if (i % 2) t.first_step.contact = 4;
      r.trials.push_back(t);
      r.per_condition[t.condition].add(t);
      r.all.add(t);
      (c == 1 ? r.held_out : r.in_distribution).add(t);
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
  EXPECT_NE(table.find("paired over 8 trials: both 1, only Baseline 1, only FiberTune 2, neither 4"),
            std::string::npos)
      << table;
  const auto j = comparison_json({base, ft}, {"Baseline", "FiberTune"});
  EXPECT_EQ(j["paired"]["success"]["only_second"], 2);
  EXPECT_EQ(j["reports"].size(), 2u);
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

}  // namespace
}  // namespace fibertune::eval
