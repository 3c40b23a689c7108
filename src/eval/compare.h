// Side-by-side comparison of policies evaluated on the same paired trials (the controlled
// protocol: every policy meets the same initial states). ref: paper Table 2 (SO-101 contact,
// lift and task success per block colour for Baseline and FiberTune, with Wilson intervals).
#pragma once

#include <nlohmann/json.hpp>

#include <cstdint>
#include <string>
#include <vector>

#include "eval/runner.h"
#include "eval/wilson.h"

namespace fibertune::eval {

// Paired outcomes of one stage for two policies over the trials both ran with the same seed.
struct PairedCounts {
  int64_t pairs = 0;
  int64_t both = 0, only_first = 0, only_second = 0, neither = 0;
};

// The second policy's rate minus the first's over paired trials, (only_second - only_first) /
// pairs, with Newcombe's interval for paired proportions (1998, method 10: the two Wilson
// intervals combined with the pairs' phi correlation) and the exact two-sided McNemar p-value
// (a sign test on the discordant pairs). `resolved` is false when the interval covers 0: the
// comparison then reports "no difference resolved".
struct PairedDifference {
  double difference = 0;
  Interval interval;
  double p_value = 1;
  bool resolved = false;
};
PairedDifference paired_difference(const PairedCounts& counts, double z = kZ95);

// Pairs trials by (condition, trial, seed); `stage` is "contact", "lift" or "success".
// Throws fibertune::Error for another stage name.
PairedCounts paired_counts(const EvalReport& first, const EvalReport& second, const std::string& stage,
                           const std::vector<std::string>& conditions = {});

// One paired trial's outcome of a stage for the two policies.
struct PairedOutcome {
  bool first = false, second = false;
};

// The paired outcomes behind paired_counts, in the first report's trial order.
std::vector<PairedOutcome> paired_outcomes(const EvalReport& first, const EvalReport& second, const std::string& stage,
                                           const std::vector<std::string>& conditions = {});

// A percentile interval for the paired difference mean(second) - mean(first) over every pair,
// from a two-stage (cluster) bootstrap that respects the seeds: each resample draws the seeds
// with replacement, then each drawn seed's pairs with replacement (ref: Davison & Hinkley 1997,
// section 3.8). `per_seed[s]` are seed s's pairs; with one seed it is the ordinary paired
// bootstrap over trials. Deterministic for a given `rng_seed`. Throws fibertune::Error when
// there are no pairs or `level` is not in (0, 1).
Interval paired_bootstrap_interval(const std::vector<std::vector<PairedOutcome>>& per_seed, int resamples = 10000,
                                   uint64_t rng_seed = 0, double level = 0.95);

// Reports of one policy on several seeds' trials, pooled: the trials concatenated (their
// episode seeds keep them apart when pairing) and counted again. The options are the first's.
// Throws fibertune::Error when the reports' conditions or held-out sets differ.
EvalReport pool_reports(const std::vector<EvalReport>& per_seed);

// One block per stage (contact, lift, task success): a row per condition, then the pooled
// in-distribution and held-out rows, a column per report (labelled by `labels`), each cell
// "k/n (pct%) [lo, hi]"; for two reports closing lines per stage with the paired outcomes and
// the paired difference (second minus first) with its interval and p-value.
// Throws fibertune::Error when the labels do not match the reports or the reports were not
// run on the same conditions and seeds (their numbers would not be comparable).
std::string comparison_table(const std::vector<EvalReport>& reports, const std::vector<std::string>& labels);

// The same as JSON: {"labels": [...], "reports": [EvalReport::to_json...], "paired": {...}}.
nlohmann::json comparison_json(const std::vector<EvalReport>& reports, const std::vector<std::string>& labels);

}  // namespace fibertune::eval
