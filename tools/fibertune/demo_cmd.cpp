// `fibertune demo`: the embedded benchmark end to end, on a CPU, in minutes (paper Section 4.3
// at toy scale): record scripted SO-101-style pick-place demonstrations of three block colours,
// train pi05-tiny twice from one seed (Baseline, task loss only; FiberTune, Eq. 8), and evaluate
// both on the same paired trials of the three training colours and the held-out green one.
//
//   DIR/dataset/              the demonstrations (LeRobot v3.0)
//   DIR/demo_config.toml      the training settings both runs share (written once; edit to taste)
//   DIR/runs/{baseline,fibertune}/   training runs (config, metrics.jsonl, checkpoints)
//   DIR/eval/{baseline,fibertune}.json
//   DIR/report.txt, report.json      the side-by-side table
//
// Every stage resumes: a rerun reuses the dataset, continues unfinished training from its last
// checkpoint and re-evaluates. The teacher of the tiny configuration has random weights (no small
// RADIO is published), so the comparison exercises the whole objective but is not the paper's
// experiment; the table says so.
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "commands.h"
#include "core/atomic_file.h"
#include "core/error.h"
#include "demo_config.h"

#if FIBERTUNE_HAVE_SIM
#include "eval/compare.h"
#include "eval/model_policy.h"
#include "eval/runner.h"
#include "sim/pickplace_env.h"
#include "sim/recorder.h"
#include "train/train_config.h"
#include "train/trainer.h"
#endif

namespace fibertune::cli {
namespace {

struct DemoArgs {
  std::string out = "fibertune-demo";
  int64_t episodes = 45;
  int64_t steps = 0;  // 0: the config's train.steps
  int trials_per_color = 8;
  uint64_t seed = 0;
  bool quick = false;
  std::vector<std::string> sets;  // extra KEY=VALUE training overrides
  std::string renderer = "osmesa";
};

#if FIBERTUNE_HAVE_SIM
const std::vector<std::string> kTrainColors = {"yellow", "orange", "purple"};
const std::vector<std::string> kEvalColors = {"yellow", "orange", "purple", "green"};
const std::vector<std::string> kVariants = {"baseline", "fibertune"};

double seconds_since(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

// A progress line rewritten in place on a terminal; in a log, only the last one.
std::function<void(int64_t, int64_t)> progress_line(const std::string& what) {
  return [what, tty = ::isatty(STDERR_FILENO) == 1](int64_t done, int64_t total) {
    if (!tty && done != total) return;
    std::fprintf(stderr, "%sdemo: %s %lld/%lld%s", tty ? "\r" : "", what.c_str(), static_cast<long long>(done),
                 static_cast<long long>(total), done == total ? "\n" : "");
  };
}

void record_dataset(const DemoArgs& a, const std::filesystem::path& dataset) {
  if (std::filesystem::exists(dataset / "meta" / "info.json")) {
    std::cout << "demo: reusing the demonstrations in " << dataset.string() << "\n";
    return;
  }
  sim::RecordOptions o;
  o.episodes = a.episodes;
  o.colors = kTrainColors;
  o.seed = a.seed;
  o.out = dataset;
  o.env.renderer = sim::parse_gl_backend(a.renderer);
  o.progress = progress_line("recording episode");
  const auto start = std::chrono::steady_clock::now();
  const auto s = sim::record_demonstrations(o);
  std::printf("demo: recorded %lld episodes (%lld frames) in %.0f s\n", static_cast<long long>(s.episodes),
              static_cast<long long>(s.frames), seconds_since(start));
}

TrainResult train_variant(const DemoArgs& a, const std::filesystem::path& dir, const std::string& variant) {
  std::vector<ConfigSource> sources = {{ConfigSource::Kind::kFile, (dir / "demo_config.toml").string()}};
  const auto set = [&](const std::string& assignment) {
    sources.push_back({ConfigSource::Kind::kOverride, assignment});
  };
  set("train.output_dir=\"" + (dir / "runs" / variant).string() + "\"");
  set("data.dataset=\"" + (dir / "dataset").string() + "\"");
  set("objective.variant=" + variant);
  if (a.steps > 0) set("train.steps=" + std::to_string(a.steps));
  for (const auto& s : a.sets) set(s);
  TrainOptions options;
  resolve_train_options(sources, options);
  std::cout << "demo: training " << variant << " (" << options.steps << " steps of " << options.data.loader.batch_size
            << " x " << options.grad_accum << " samples)\n";
  const auto start = std::chrono::steady_clock::now();
  auto result = train(options);
  std::printf("demo: %s trained to step %lld in %.0f s\n", variant.c_str(), static_cast<long long>(result.steps_done),
              seconds_since(start));
  return result;
}

eval::EvalReport evaluate(const DemoArgs& a, const std::filesystem::path& checkpoint, const std::string& variant) {
  eval::ModelPolicy policy(checkpoint.string(), eval::ModelPolicyOptions{});
  sim::PickPlaceOptions eo;
  eo.renderer = sim::parse_gl_backend(a.renderer);
  eo.render = false;  // the runner renders when the policy needs images
  sim::PickPlaceEnv env(eo);
  eval::RunnerOptions ro;
  ro.conditions = kEvalColors;
  ro.held_out = {"green"};
  ro.trials_per_condition = a.trials_per_color;
  ro.seed = a.seed + 1;  // evaluation episodes are not the recorded ones
  ro.progress = progress_line("evaluating " + variant + ", trial");
  return eval::run_evaluation(env, policy, ro);
}

void run_demo(DemoArgs a) {
  if (a.quick) {
    a.episodes = std::min<int64_t>(a.episodes, 6);
    a.steps = a.steps > 0 ? a.steps : 40;
    a.trials_per_color = std::min(a.trials_per_color, 2);
  }
  check(a.episodes >= 3, "demo: --episodes must be >= 3 (one per training colour), got ", a.episodes);
  check(a.trials_per_color >= 1, "demo: --trials-per-color must be >= 1");
  const std::filesystem::path dir = a.out;
  std::filesystem::create_directories(dir / "eval");
  const auto config = dir / "demo_config.toml";
  if (!std::filesystem::exists(config)) write_file_atomically(config, kDemoConfigToml);
  const auto start = std::chrono::steady_clock::now();

  record_dataset(a, dir / "dataset");
  std::vector<eval::EvalReport> reports;
  for (const auto& variant : kVariants) {
    const auto trained = train_variant(a, dir, variant);
    reports.push_back(evaluate(a, trained.last_checkpoint, variant));
    write_file_atomically(dir / "eval" / (variant + ".json"), reports.back().to_json().dump(2) + "\n");
  }

  const std::vector<std::string> labels = {"Baseline", "FiberTune"};
  std::string text =
      "fibertune demo: pi05-tiny on the embedded pick-place, " + std::to_string(a.trials_per_color) +
      " paired trials per colour (green held out)\n"
      "The tiny teacher has random weights: this exercises the whole objective at toy scale; it is not\n"
      "the paper's experiment.\n\n" +
      eval::comparison_table(reports, labels);
  write_file_atomically(dir / "report.txt", text);
  write_file_atomically(dir / "report.json", eval::comparison_json(reports, labels).dump(2) + "\n");
  std::cout << "\n" << text;
  std::printf("demo: done in %.0f s; report in %s\n", seconds_since(start), (dir / "report.txt").c_str());
}
#else
void run_demo(const DemoArgs&) {
  fail("'fibertune demo' is not available: the pick-place benchmark was not built (MuJoCo or the GL ",
       "headers were not found at configure time; Debian: libmujoco-dev libosmesa6-dev libegl-dev)");
}
#endif

}  // namespace

void register_demo(CLI::App& app, Action& action) {
  static DemoArgs args;
  auto* d = app.add_subcommand("demo", "Run the embedded benchmark comparison end to end (Baseline vs FiberTune)");
  d->add_option("--out", args.out, "Output folder (reused and resumed when it exists)")->capture_default_str();
  d->add_option("--episodes", args.episodes, "Demonstrations to record (colours in turn)")->capture_default_str();
  d->add_option("--steps", args.steps, "Optimiser steps per run (0: the config's)")->capture_default_str();
  d->add_option("--trials-per-color", args.trials_per_color, "Evaluation trials per block colour")
      ->capture_default_str();
  d->add_option("--seed", args.seed, "Base seed of the recorded and evaluated episodes")->capture_default_str();
  d->add_option("--set", args.sets, "Training override KEY=VALUE (repeatable), e.g. --set optim.lr=1e-4");
  d->add_option("--renderer", args.renderer, "osmesa or egl")->capture_default_str();
  d->add_flag("--quick", args.quick, "A smoke run: 6 episodes, 40 steps, 2 trials per colour");
  d->callback([&action] { action = [] { run_demo(args); }; });
}

}  // namespace fibertune::cli
