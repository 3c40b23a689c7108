// Tests of the evaluation layer: Wilson intervals against the paper's reported values, and the
// runner's chunking, replanning, seed pairing and counting on a scripted in-memory Env.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <map>
#include <set>
#include <string>
#include <vector>

#include "core/error.h"
#include "eval/runner.h"
#include "eval/temporal_ensemble.h"
#include "eval/wilson.h"
#include "support/test_support.h"

namespace fibertune::eval {
namespace {

TEST(Wilson, MatchesThePapersIntervals) {
  // ref: paper Table C.5 (SO-101 rows), percentages to one decimal.
  const struct {
    int64_t k, n;
    double lo, hi;
  } rows[] = {{120, 128, 88.2, 96.8}, {124, 128, 92.2, 98.8}, {104, 128, 73.6, 87.1}, {106, 128, 75.3, 88.4},
              {93, 128, 64.4, 79.6},  {100, 128, 70.2, 84.4}, {78, 96, 72.3, 87.8},   {80, 96, 74.6, 89.5},
              {15, 32, 30.9, 63.6},   {20, 32, 45.3, 77.1}};
  for (const auto& r : rows) {
    const Interval ci = wilson_interval(r.k, r.n);
    EXPECT_NEAR(100 * ci.lo, r.lo, 0.051) << r.k << "/" << r.n;
    EXPECT_NEAR(100 * ci.hi, r.hi, 0.051) << r.k << "/" << r.n;
  }
}

TEST(Wilson, EdgesAndErrors) {
  const Interval none = wilson_interval(0, 32);
  EXPECT_DOUBLE_EQ(none.lo, 0);
  EXPECT_NEAR(none.hi, 0.1072, 1e-4);  // z^2 / (n + z^2)
  const Interval all = wilson_interval(32, 32);
  EXPECT_NEAR(all.lo, 1 - 0.1072, 1e-4);
  EXPECT_DOUBLE_EQ(all.hi, 1);
  const Interval empty = wilson_interval(0, 0);
  EXPECT_EQ(empty.lo, 0);
  EXPECT_EQ(empty.hi, 1);
  EXPECT_THROW(wilson_interval(5, 4), Error);
  EXPECT_THROW(wilson_interval(-1, 4), Error);
}

// An Env whose outcome is scripted by the seed: stages are reached at fixed steps when the
// seed's low bits say so. Records every reset seed and every action.
class ScriptedEnv : public eval::Env {
 public:
  std::vector<std::string> conditions() const override { return {"a", "b", "c"}; }
  void set_condition(const std::string& c) override { condition_ = c; }
  eval::Observation reset(uint64_t seed) override {
    seeds.push_back({condition_, seed});
    seed_ = seed;
    step_ = 0;
    stages_ = {};
    return observe();
  }
  eval::StepResult step(std::span<const float> action) override {
    actions.emplace_back(action.begin(), action.end());
    eval::StepResult r;
    if (step_ == 2 && (seed_ & 1)) stages_.contact = step_;
    if (step_ == 4 && (seed_ & 1) && (seed_ & 2)) stages_.lift = step_;
    if (step_ == 6 && (seed_ & 1) && (seed_ & 2) && (seed_ & 4)) stages_.success = step_;
    ++step_;
    r.done = stages_.success >= 0 || step_ >= max_steps();
    if (r.done && stages_.success < 0) r.failure = "time limit";
    r.stages = {stages_.contact >= 0, stages_.lift >= 0, stages_.success >= 0};
    r.observation = observe();
    return r;
  }
  int action_dim() const override { return 2; }
  double control_hz() const override { return 30; }
  int64_t max_steps() const override { return 12; }
  const eval::StageSteps& stage_steps() const override { return stages_; }
  void set_render(bool) override {}
  std::vector<std::string> camera_names() const override { return {}; }

  std::vector<std::pair<std::string, uint64_t>> seeds;
  std::vector<std::vector<float>> actions;

 private:
  eval::Observation observe() const {
    eval::Observation o;
    o.step = step_;
    o.state = {static_cast<float>(step_), 0};
    return o;
  }
  std::string condition_ = "a";
  uint64_t seed_ = 0;
  int64_t step_ = 0;
  eval::StageSteps stages_;
};

TEST(TemporalEnsemble, WeightsEveryChunkCoveringTheStepOldestFirst) {
  // Two-step chunks of one action each: the chunk from step 0 predicts 10, 11; from step 1,
  // 20, 21; from step 2, 30, 31.
  TemporalEnsemble uniform(1, 0.0);
  const std::vector<float> c0 = {10, 11}, c1 = {20, 21}, c2 = {30, 31};
  uniform.add(0, c0, 2);
  EXPECT_EQ(uniform.action(0), std::vector<float>{10});
  uniform.add(1, c1, 2);
  EXPECT_EQ(uniform.action(1), std::vector<float>{15.5f});  // (11 + 20) / 2
  uniform.add(2, c2, 2);
  EXPECT_EQ(uniform.action(2), std::vector<float>{25.5f});  // chunk 0 no longer covers step 2

  // w_i = exp(-coeff i), i = 0 the oldest: coeff ln 3 weighs the older chunk 3:1.
  TemporalEnsemble older(1, std::log(3.0));
  older.add(0, c0, 2);
  older.add(1, c1, 2);
  EXPECT_NEAR(older.action(1)[0], (3 * 11 + 1 * 20) / 4.0f, 1e-5);
  TemporalEnsemble newer(1, -std::log(3.0));
  newer.add(0, c0, 2);
  newer.add(1, c1, 2);
  EXPECT_NEAR(newer.action(1)[0], (1 * 11 + 3 * 20) / 4.0f, 1e-5);

  // Every dimension on its own; reset forgets.
  TemporalEnsemble two(2, 0.0);
  two.add(0, std::vector<float>{1, -1}, 1);
  two.add(0, std::vector<float>{3, -3}, 1);
  EXPECT_EQ(two.action(0), (std::vector<float>{2, -2}));
  two.reset();
  fibertune::testing::expect_error([&] { two.action(0); }, {"no stored chunk covers step 0"});
}

TEST(TemporalEnsemble, RejectsMisshapenChunksAndSteppingBack) {
  TemporalEnsemble e(2, 0.01);
  fibertune::testing::expect_error(
      [&] {
        e.add(0, std::vector<float>{1, 2, 3}, 2);
      },
      {"chunk of 3 values, expected 2 x 2"});
  e.add(5, std::vector<float>{1, 2}, 1);
  fibertune::testing::expect_error(
      [&] {
        e.add(4, std::vector<float>{1, 2}, 1);
      },
      {"chunk at step 4 after one at step 5"});
  fibertune::testing::expect_error([&] { e.action(6); }, {"no stored chunk covers step 6"});
  EXPECT_THROW(TemporalEnsemble(0, 0.0), Error);
  EXPECT_THROW(TemporalEnsemble(1, std::nan("")), Error);
}

// Returns chunks whose actions are (query step, index in chunk).
class CountingPolicy : public Policy {
 public:
  explicit CountingPolicy(int horizon) : horizon_(horizon) {}
  std::string name() const override { return "counting"; }
  void reset(uint64_t) override {}
  torch::Tensor sample_actions(const eval::Observation& obs) override {
    ++queries;
    auto t = torch::empty({horizon_, 2});
    for (int i = 0; i < horizon_; ++i) {
      t[i][0] = static_cast<float>(obs.step);
      t[i][1] = static_cast<float>(i);
    }
    return t;
  }
  bool needs_images() const override { return false; }
  int queries = 0;

 private:
  int horizon_;
};

TEST(Runner, ExecutesTheFirstNActionsOfEachChunk) {
  ScriptedEnv env;
  CountingPolicy policy(8);
  RunnerOptions o;
  o.conditions = {"a"};
  o.trials_per_condition = 1;
  o.replan_steps = 3;
  run_evaluation(env, policy, o, "scripted");
  ASSERT_GE(env.actions.size(), 6u);
  for (size_t t = 0; t < env.actions.size(); ++t) {
    EXPECT_EQ(env.actions[t][0], static_cast<float>(t / 3 * 3)) << t;  // queried at 0, 3, 6, ...
    EXPECT_EQ(env.actions[t][1], static_cast<float>(t % 3)) << t;
  }
  // A chunk shorter than replan_steps is used whole.
  ScriptedEnv env2;
  CountingPolicy short_policy(2);
  run_evaluation(env2, short_policy, o, "scripted");
  EXPECT_EQ(env2.actions[2][0], 2.0f);
  EXPECT_EQ(env2.actions[2][1], 0.0f);
}

TEST(Runner, ExecutesTheTemporalEnsembleWhenAsked) {
  // Queried every step with 8-step chunks of (query step, index): the uniform ensemble at step
  // t averages the chunks from steps max(0, t - 7) .. t.
  ScriptedEnv env;
  CountingPolicy policy(8);
  RunnerOptions o;
  o.conditions = {"a"};
  o.trials_per_condition = 1;
  o.replan_steps = 1;
  o.temporal_ensemble = 0.0;
  const auto report = run_evaluation(env, policy, o, "scripted");
  ASSERT_EQ(env.actions.size(), 12u);
  for (size_t t = 0; t < env.actions.size(); ++t) {
    const double first = t >= 7 ? t - 7.0 : 0.0;
    const double mean_query = (first + t) / 2, mean_index = t - mean_query;
    EXPECT_FLOAT_EQ(env.actions[t][0], static_cast<float>(mean_query)) << t;
    EXPECT_FLOAT_EQ(env.actions[t][1], static_cast<float>(mean_index)) << t;
  }
  EXPECT_EQ(policy.queries, 12);
  // Queried every 3 steps, step 4 mixes the chunks from steps 0 and 3.
  ScriptedEnv env3;
  o.replan_steps = 3;
  run_evaluation(env3, policy, o, "scripted");
  EXPECT_FLOAT_EQ(env3.actions[4][0], 1.5f);
  EXPECT_FLOAT_EQ(env3.actions[4][1], 2.5f);  // (4 + 1) / 2
  // The coefficient travels with the report; a report without the field has none.
  const auto j = report.to_json();
  EXPECT_EQ(j["temporal_ensemble"], 0.0);
  EXPECT_EQ(EvalReport::from_json(j, "eval.json").options.temporal_ensemble, 0.0);
  auto old = j;
  old.erase("temporal_ensemble");
  EXPECT_FALSE(EvalReport::from_json(old, "eval.json").options.temporal_ensemble);
}

TEST(Runner, SeedsArePairedAcrossPoliciesAndIndependentOfConditionOrder) {
  ScriptedEnv e1, e2;
  CountingPolicy p1(1), p2(5);
  RunnerOptions o;
  o.conditions = {"a", "b", "c"};
  o.trials_per_condition = 4;
  o.seed = 99;
  run_evaluation(e1, p1, o, "scripted");
  o.conditions = {"c", "a", "b"};
  o.replan_steps = 2;
  run_evaluation(e2, p2, o, "scripted");
  std::set<std::pair<std::string, uint64_t>> s1(e1.seeds.begin(), e1.seeds.end()), s2(e2.seeds.begin(), e2.seeds.end());
  EXPECT_EQ(s1, s2);
  EXPECT_EQ(s1.size(), 12u);  // all distinct
  EXPECT_EQ(trial_seed(99, "a", 0), e1.seeds[0].second);
  EXPECT_NE(trial_seed(99, "a", 0), trial_seed(100, "a", 0));
}

TEST(Runner, CountsStagesPerConditionAndPooled) {
  ScriptedEnv env;
  CountingPolicy policy(4);
  RunnerOptions o;
  o.conditions = {"a", "b", "c"};
  o.held_out = {"c"};
  o.trials_per_condition = 16;
  o.seed = 5;
  const auto report = run_evaluation(env, policy, o, "scripted");
  // Expected counts from the seeds the runner used (the env's scripted rule).
  std::map<std::string, StageCounts> expect;
  for (const auto& [c, seed] : env.seeds) {
    auto& e = expect[c];
    ++e.trials;
    e.contact += (seed & 1) != 0;
    e.lift += (seed & 3) == 3;
    e.success += (seed & 7) == 7;
  }
  int64_t total_success = 0, id_success = 0;
  for (const auto& c : o.conditions) {
    const auto& got = report.per_condition.at(c);
    EXPECT_EQ(got.trials, 16);
    EXPECT_EQ(got.contact, expect[c].contact) << c;
    EXPECT_EQ(got.lift, expect[c].lift) << c;
    EXPECT_EQ(got.success, expect[c].success) << c;
    total_success += got.success;
    if (c != "c") id_success += got.success;
  }
  EXPECT_EQ(report.all.trials, 48);
  EXPECT_EQ(report.all.success, total_success);
  EXPECT_EQ(report.in_distribution.trials, 32);
  EXPECT_EQ(report.in_distribution.success, id_success);
  EXPECT_EQ(report.held_out.trials, 16);
  // Trials record first stage steps and failures.
  for (const auto& t : report.trials) {
    if (t.first_step.success >= 0) {
      EXPECT_EQ(t.first_step.success, 6);
      EXPECT_TRUE(t.failure.empty());
    } else {
      EXPECT_EQ(t.failure, "time limit");
      EXPECT_EQ(t.steps, 12);
    }
  }
  const auto j = report.to_json();
  EXPECT_EQ(j["all"]["trials"], 48);
  const Interval ci = wilson_interval(report.all.success, 48);
  EXPECT_DOUBLE_EQ(j["all"]["success"]["wilson95"][0].get<double>(), ci.lo);
  EXPECT_EQ(j["trials"].size(), 48u);
  EXPECT_NE(report.table().find("held-out"), std::string::npos);

  // Read back from its JSON, the report is the same: counts, trials and table.
  const auto back = EvalReport::from_json(j, "eval.json");
  EXPECT_EQ(back.to_json(), j);
  EXPECT_EQ(back.table(), report.table());
  auto broken = j;
  broken["trials"][3].erase("seed");
  fibertune::testing::expect_error([&] { EvalReport::from_json(broken, "eval.json"); }, {"eval.json", "'seed'"});
  broken = j;
  broken["trials"][0]["steps"] = "many";
  fibertune::testing::expect_error([&] { EvalReport::from_json(broken, "eval.json"); }, {"eval.json", "wrong type"});
}

TEST(Runner, RejectsBadChunksAndOptions) {
  class BadPolicy : public CountingPolicy {
   public:
    BadPolicy() : CountingPolicy(1) {}
    torch::Tensor sample_actions(const eval::Observation&) override { return torch::zeros({3}); }
  };
  ScriptedEnv env;
  BadPolicy bad;
  RunnerOptions o;
  o.conditions = {"a"};
  o.trials_per_condition = 1;
  try {
    run_evaluation(env, bad, o, "scripted");
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("expected [horizon, 2]"), std::string::npos) << e.what();
  }
  CountingPolicy good(1);
  o.conditions = {"zzz"};
  EXPECT_THROW(run_evaluation(env, good, o, "scripted"), Error);
  o.conditions = {"a"};
  o.held_out = {"b"};
  EXPECT_THROW(run_evaluation(env, good, o, "scripted"), Error);
  o.held_out = {};
  o.replan_steps = 0;
  EXPECT_THROW(run_evaluation(env, good, o, "scripted"), Error);
  o.replan_steps = 1;
  o.temporal_ensemble = std::numeric_limits<double>::infinity();
  EXPECT_THROW(run_evaluation(env, good, o, "scripted"), Error);
}

}  // namespace
}  // namespace fibertune::eval
