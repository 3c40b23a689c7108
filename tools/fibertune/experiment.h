// The controlled fine-tuning experiment behind `fibertune demo` and `fibertune compare` (paper
// Section 4.3 at toy scale). A base policy is fine-tuned on a narrower, new task (the near-box
// layout, a box where the base never placed a block; yellow, orange and purple blocks) once per
// arm and seed. Every arm of a seed starts
// from the same base, sees the same batches in the same order (checked through the trainers'
// batch_chain) with the same flow noise and budget; seeds vary the fine-tuning (flow noise,
// data order) and the evaluation episodes together, identically across arms. The base and
// every run are evaluated on the same paired trials (green held out) and diagnosed on the same
// held-out frames of every colour. Stages run as single-thread child processes, `jobs` at once.
//
//   DIR/config.toml                    the fine-tuning settings every arm shares (written once)
//   DIR/dataset/, DIR/diagnostic/      target demonstrations; diagnostic frames of every colour
//   DIR/runs/<arm>/seed_<s>/           training runs (config, metrics.jsonl, checkpoints)
//   DIR/eval/<arm>/seed_<s>/eval.json  (arm "base" included)
//   DIR/diagnostics/base.json, DIR/diagnostics/<arm>/seed_<s>.json
//   DIR/report.json, report.md, report.html, logs/
//
// Every stage resumes: a rerun reuses what is complete and redoes the rest.
#pragma once

#include <CLI/CLI.hpp>

#include <cstdint>
#include <string>
#include <vector>

namespace fibertune::cli::experiment {

struct Arm {
  std::string key;       // folder and JSON key: "baseline", "fibertune", "fibertune_10x"
  std::string label;     // as reported: "Baseline", "FiberTune", "FiberTune 10x"
  std::string variant;   // objective.variant
  double aux_scale = 1;  // factor on the config's lambda_align and lambda_rank
};

// "baseline,fibertune,residual_rank,fibertune:10x": variant names (objective/variant.h), each
// optionally with ":<factor>x" scaling both aux coefficients. Baseline, the reference of every
// paired difference, must be among them. Throws fibertune::Error naming the bad entry.
std::vector<Arm> parse_arms(const std::string& list);

struct Options {
  std::string command = "demo";  // the command's name in messages and the report
  std::string out;
  std::vector<Arm> arms;
  int seeds = 1;
  int64_t episodes = 60;  // target demonstrations
  int64_t steps = 0;      // 0: the config's train.steps
  int trials_per_color = 16;
  int distractors = 1;            // in the evaluation scenes
  uint64_t seed = 0;              // base of the recorded and evaluated episodes' seeds
  bool quick = false;             // the smallest size of every stage
  std::vector<std::string> sets;  // extra KEY=VALUE training overrides
  std::string config;             // empty: the embedded configs/pi05_mini_pickplace.toml
  std::string base;               // empty: the shipped asset
  std::string teacher;            // empty: the shipped asset
  std::string renderer = "osmesa";
  int jobs = 0;  // child processes at once (0: the machine's cores)
};

// Runs (or resumes) every stage and writes the report. Throws fibertune::Error naming the
// stage, child or file that failed, or saying that the benchmark was not built.
void run(Options options);

// The options `demo` and `compare` share, bound to `options` on `command`
// (experiment_options.cpp).
void add_options(CLI::App& command, Options& options);

}  // namespace fibertune::cli::experiment
