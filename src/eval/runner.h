// The evaluation runner: drives any Policy through episodes of any Env with fixed, paired
// seeds (trial i of condition c starts from the same state for every policy), counts the
// stages each episode reached and reports them per condition and pooled, with Wilson 95%
// intervals. ref: paper Table 2 and Table C.6 (contact / lift / task success per block colour,
// in-distribution vs held-out).
#pragma once

#include <nlohmann/json.hpp>

#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "eval/env.h"
#include "eval/policy.h"

namespace fibertune::eval {

struct RunnerOptions {
  std::vector<std::string> conditions;  // e.g. yellow, orange, purple, green
  std::vector<std::string> held_out;    // the subset that is out of distribution (green)
  int trials_per_condition = 32;
  uint64_t seed = 0;     // base of the paired episode seeds
  int replan_steps = 5;  // actions executed from each chunk before re-querying
  // When set, the runner queries every replan_steps steps and executes the temporal ensemble
  // of every chunk covering the step with this coefficient (eval/temporal_ensemble.h) instead
  // of the newest chunk's actions.
  std::optional<double> temporal_ensemble;
  // Rollout videos (front | wrist side by side) for the first `videos_per_condition` trials of
  // each condition, under `video_dir` (nothing saved when empty).
  int videos_per_condition = 0;
  std::filesystem::path video_dir;
  // Called after each trial (for progress output).
  std::function<void(int64_t done, int64_t total)> progress;
};

// The seed of trial `trial` of `condition`: a pure function of (base, condition name, trial),
// so results pair across policies and do not depend on the order conditions are listed in.
uint64_t trial_seed(uint64_t base, const std::string& condition, int64_t trial);

struct TrialResult {
  std::string condition;
  int64_t trial = 0;
  uint64_t seed = 0;
  eval::StageSteps first_step;  // first control step of each stage, -1 if not reached
  int64_t steps = 0;
  std::string failure;  // empty on success
  std::string video;    // path of the saved rollout, if any
};

struct StageCounts {
  int64_t trials = 0, contact = 0, lift = 0, success = 0;
  void add(const TrialResult& t);
};

struct EvalReport {
  std::string policy;
  std::string env;
  RunnerOptions options;
  std::vector<TrialResult> trials;
  std::map<std::string, StageCounts> per_condition;
  StageCounts all, in_distribution, held_out;

  // Appends a trial and counts it (held out when its condition is in options.held_out).
  void add(TrialResult trial);

  // The report as JSON: counts, rates and Wilson 95% intervals per condition and pooled, and
  // every trial's first stage steps.
  nlohmann::json to_json() const;
  // The report to_json wrote (e.g. `fibertune eval --out DIR`'s eval.json), with its counts
  // recomputed from the trials. Throws fibertune::Error naming `label` and the field that is
  // missing or of the wrong type.
  static EvalReport from_json(const nlohmann::json& json, const std::string& label);
  // A text table in the paper's layout: one row per condition and pooled rows, each stage as
  // "k/n (pct%) [lo, hi]".
  std::string table() const;
};

// Runs trials_per_condition episodes of every condition. Throws fibertune::Error on an
// unknown condition, a chunk of the wrong shape, or options out of range.
EvalReport run_evaluation(eval::Env& env, Policy& policy, const RunnerOptions& options,
                          const std::string& env_name = "pickplace");

}  // namespace fibertune::eval
