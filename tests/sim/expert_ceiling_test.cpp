// The scripted expert's success rate over the paper's evaluation protocol (32 trials per
// colour, paired seeds, replanning every 5 steps of a 10-step chunk): the benchmark's ceiling
// must be >= 95% for every colour, the held-out green included. Label `slow` (~30 s).
#include <gtest/gtest.h>

#include "eval/expert_policy.h"
#include "eval/runner.h"
#include "sim/pickplace_env.h"

namespace fibertune::sim {
namespace {

TEST(ExpertCeiling, AtLeast95PercentPerColourOver32Trials) {
  PickPlaceOptions o;
  o.render = false;
  PickPlaceEnv env(o);
  eval::ExpertPolicy expert(10);
  eval::RunnerOptions ro;
  ro.conditions = {"yellow", "orange", "purple", "green"};
  ro.held_out = {"green"};
  ro.trials_per_condition = 32;
  ro.seed = 2024;
  const auto report = eval::run_evaluation(env, expert, ro);
  for (const auto& c : ro.conditions) {
    const auto& k = report.per_condition.at(c);
    EXPECT_GE(k.success, 31) << c << "\n" << report.table();  // 31/32 = 96.9%
    EXPECT_GE(k.lift, k.success);
    EXPECT_GE(k.contact, k.lift);
  }
}

TEST(ExpertCeiling, HoldsWithDistractors) {
  PickPlaceOptions o;
  o.render = false;
  o.scene.num_distractors = 2;
  PickPlaceEnv env(o);
  eval::ExpertPolicy expert(10);
  eval::RunnerOptions ro;
  ro.conditions = {"yellow", "green"};
  ro.trials_per_condition = 16;
  const auto report = eval::run_evaluation(env, expert, ro);
  EXPECT_GE(report.all.success, 31) << report.table();
}

}  // namespace
}  // namespace fibertune::sim
