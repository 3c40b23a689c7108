// `fibertune demo`: the embedded benchmark end to end on a CPU (paper Section 4.3 at toy scale).
// The shipped base policy (assets/pi05_mini_sim_base: pi05-mini pretrained on every block
// colour in the standard layout) is fine-tuned on a narrower, new task, the mirrored layout with
// yellow, orange and purple blocks only, twice from the same start on the same batches:
// Baseline (task loss only) and FiberTune (Eq. 8, against the shipped tiny teacher
// assets/radio_tiny_sim.safetensors). Base and both arms are then evaluated on the same paired
// trials of the three colours and the held-out green one, and their hooked tokens are
// diagnosed (paper Table 3) on frames of every colour. The arms train and evaluate as parallel
// single-thread child processes.
//
//   DIR/demo_config.toml        the fine-tuning settings both arms share (written once)
//   DIR/dataset/                the target demonstrations (LeRobot v3.0)
//   DIR/diagnostic/             held-out frames of every colour, for the diagnostics
//   DIR/runs/{baseline,fibertune}/   training runs (config, metrics.jsonl, checkpoints)
//   DIR/eval/{base,baseline,fibertune}/eval.json
//   DIR/diagnostics/{base,baseline,fibertune}.json
//   DIR/report.json, report.md, report.html, logs/
//
// Every stage resumes: a rerun reuses what is complete and redoes the rest.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iostream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "commands.h"
#include "core/assets.h"
#include "core/atomic_file.h"
#include "core/error.h"
#include "demo_config.h"

#if FIBERTUNE_HAVE_SIM
#include "demo_stages.h"
#include "eval/compare.h"
#include "report/demo_report.h"
#include "train/train_config.h"
#endif

namespace fibertune::cli {
namespace {

struct DemoArgs {
  std::string out = "fibertune-demo";
  int64_t episodes = 60;
  int64_t steps = 0;  // 0: the config's train.steps
  int trials_per_color = 16;
  int distractors = 1;  // in the evaluation scenes
  uint64_t seed = 0;
  bool quick = false;
  std::vector<std::string> sets;  // extra KEY=VALUE training overrides
  std::string base;     // empty: the shipped asset
  std::string teacher;  // empty: the shipped asset
  std::string renderer = "osmesa";
};

#if FIBERTUNE_HAVE_SIM
namespace fs = std::filesystem;

const std::vector<std::string> kTrainColors = {"yellow", "orange", "purple"};
const std::vector<std::string> kEvalColors = {"yellow", "orange", "purple", "green"};
const std::vector<std::string> kVariants = {"baseline", "fibertune"};
const std::vector<std::string> kArms = {"base", "baseline", "fibertune"};
// The diagnostics' instruction: without a colour word, so that colour decodability measures what
// the hooked tokens took from the image (pi0.5's prefix attends both ways: the image tokens also
// see the prompt).
constexpr const char* kNeutralPrompt = "pick up the block and place it in the box";
// Diagnostic frames: demonstrations of every colour in the target layout (full, quick).
int64_t diagnostic_episodes_per_color(bool quick) { return quick ? 1 : 2; }
int64_t diagnostic_frames(bool quick) { return quick ? 32 : 256; }

struct Paths {
  fs::path dir, base, teacher;
  fs::path config() const { return dir / "demo_config.toml"; }
  fs::path run(const std::string& v) const { return dir / "runs" / v; }
  fs::path eval(const std::string& arm) const { return dir / "eval" / arm; }
  fs::path diagnostics(const std::string& arm) const { return dir / "diagnostics" / (arm + ".json"); }
  fs::path log(const std::string& name) const { return dir / "logs" / (name + ".log"); }
  fs::path checkpoint(const std::string& arm) const { return arm == "base" ? base : run(arm); }
};

// The target task's demonstrations and the diagnostic frames, recorded side by side.
void record_stage(const DemoArgs& a, const Paths& p) {
  std::vector<demo::Child> children;
  const auto record = [&](const std::string& name, std::vector<std::string> args) {
    if (fs::exists(p.dir / name / "meta" / "info.json")) {
      std::cout << "demo: reusing " << (p.dir / name).string() << "\n";
      return;
    }
    fs::remove_all(p.dir / name);
    args.insert(args.begin(), {"--threads", "1", "sim", "record", "--out", (p.dir / name).string(), "--layout",
                               "mirrored", "--renderer", a.renderer});
    children.push_back({"recording " + name, args, p.log("record_" + name)});
  };
  record("dataset", {"--episodes", std::to_string(a.episodes), "--colors", demo::comma_joined(kTrainColors), "--distractors",
                     "0,1", "--action-noise", "1.5", "--seed", std::to_string(a.seed)});
  const auto& every = demo::palette_names();
  record("diagnostic", {"--episodes", std::to_string(diagnostic_episodes_per_color(a.quick) * static_cast<int64_t>(every.size())),
                        "--colors", demo::comma_joined(every), "--seed", std::to_string(a.seed + 2)});
  if (children.empty()) return;
  std::cout << "demo: recording " << a.episodes << " target demonstrations (mirrored layout, "
            << demo::comma_joined(kTrainColors) << ") and the diagnostic frames\n";
  demo::run_parallel(children);
}

std::vector<std::string> train_overrides(const DemoArgs& a, const Paths& p, const std::string& variant) {
  std::vector<std::string> o = {
      "--train.output_dir=" + p.run(variant).string(), "--data.dataset=" + (p.dir / "dataset").string(),
      "--objective.variant=" + variant, "--policy.pretrained=" + p.base.string(),
      "--teacher.weights=" + p.teacher.string()};
  if (a.steps > 0) o.push_back("--train.steps=" + std::to_string(a.steps));
  for (const auto& s : a.sets) o.push_back("--" + s);
  return o;
}

void train_stage(const DemoArgs& a, const Paths& p) {
  std::vector<demo::Child> children;
  for (const auto& v : kVariants) {
    std::vector<std::string> args = {"--threads", "1", "train", "--config", p.config().string()};
    const auto o = train_overrides(a, p, v);
    args.insert(args.end(), o.begin(), o.end());
    children.push_back({"training " + v, args, p.log("train_" + v)});
  }
  std::cout << "demo: fine-tuning the base twice, Baseline and FiberTune, side by side\n";
  demo::run_parallel(children);
}

void eval_stage(const DemoArgs& a, const Paths& p) {
  std::vector<demo::Child> children;
  for (const auto& arm : kArms) {
    if (fs::exists(p.eval(arm) / "eval.json")) continue;
    children.push_back({"evaluating " + arm,
                        {"--threads", "1", "eval", "--checkpoint", p.checkpoint(arm).string(), "--trials-per-color",
                         std::to_string(a.trials_per_color), "--colors", demo::comma_joined(kEvalColors), "--held-out", "green",
                         "--layout", "mirrored", "--distractors", std::to_string(a.distractors), "--seed",
                         std::to_string(a.seed + 1), "--renderer", a.renderer, "--out", p.eval(arm).string()},
                        p.log("eval_" + arm)});
  }
  if (children.empty()) return;
  std::cout << "demo: evaluating the base and both arms on " << a.trials_per_color
            << " paired trials per colour (mirrored layout, green held out)\n";
  demo::run_parallel(children);
}

void diagnose_stage(const DemoArgs& a, const Paths& p) {
  std::vector<demo::Child> children;
  for (const auto& arm : kArms) {
    if (fs::exists(p.diagnostics(arm))) continue;
    children.push_back({"diagnosing " + arm,
                        {"--threads", "1", "diagnose", "--checkpoint", p.checkpoint(arm).string(), "--dataset",
                         (p.dir / "diagnostic").string(), "--max-frames", std::to_string(diagnostic_frames(a.quick)),
                         "--teacher-weights", p.teacher.string(), "--prompt", kNeutralPrompt, "--json-out",
                         p.diagnostics(arm).string()},
                        p.log("diagnose_" + arm)});
  }
  if (children.empty()) return;
  fs::create_directories(p.dir / "diagnostics");
  std::cout << "demo: diagnostics of the hooked tokens on " << diagnostic_frames(a.quick)
            << " frames of every colour\n";
  demo::run_parallel(children);
}

// The metrics.jsonl lines of a run, as an array.
nlohmann::json read_metrics(const fs::path& run) {
  nlohmann::json rows = nlohmann::json::array();
  std::ifstream in(run / "metrics.jsonl");
  std::string line;
  while (std::getline(in, line))
    if (!line.empty()) rows.push_back(nlohmann::json::parse(line, nullptr, /*allow_exceptions=*/false));
  return rows;
}

nlohmann::json paired_json(const eval::EvalReport& first, const eval::EvalReport& second) {
  nlohmann::json out;
  const std::vector<std::pair<std::string, std::vector<std::string>>> splits = {
      {"all", kEvalColors}, {"in_distribution", kTrainColors}, {"held_out", {"green"}}};
  for (const auto& [split, colors] : splits) {
    for (const char* stage : {"contact", "lift", "success"}) {
      const auto c = eval::paired_counts(first, second, stage, colors);
      nlohmann::json j = {{"pairs", c.pairs}, {"only_first", c.only_first}, {"only_second", c.only_second}};
      if (c.pairs > 0) {
        const auto d = eval::paired_difference(c);
        j["difference"] = d.difference;
        j["newcombe95"] = {d.interval.lo, d.interval.hi};
        j["mcnemar_p"] = d.p_value;
        j["resolved"] = d.resolved;
      }
      out[split][stage] = j;
    }
  }
  return out;
}

nlohmann::json protocol_json(const DemoArgs& a, const Paths& p) {
  TrainOptions t;
  std::vector<ConfigSource> sources = {{ConfigSource::Kind::kFile, p.config().string()}};
  for (const auto& s : a.sets) sources.push_back({ConfigSource::Kind::kOverride, s});
  resolve_train_options(sources, t);
  const auto steps = a.steps > 0 ? a.steps : t.steps;
  const auto& o = t.objective;
  return {
      {"base", p.base.string()},
      {"teacher", p.teacher.string()},
      {"target", {{"episodes", a.episodes}, {"colors", kTrainColors}, {"layout", "mirrored"},
                  {"distractors", {0, 1}}, {"action_noise_deg", 1.5}, {"seed", a.seed}}},
      {"training", {{"steps", steps}, {"batch_size", t.data.loader.batch_size}, {"peak_lr", t.schedule.peak_lr},
                    {"decay_lr", t.schedule.decay_lr}, {"warmup_steps", t.schedule.warmup_steps},
                    {"lambda_align", o.schedule.lambda_align}, {"lambda_rank", o.schedule.lambda_rank},
                    {"aux_warmup_steps", o.schedule.warmup_steps}, {"seed", t.seed},
                    {"data_seed", t.data.loader.seed}}},
      {"evaluation", {{"trials_per_color", a.trials_per_color}, {"colors", kEvalColors}, {"held_out", {"green"}},
                      {"layout", "mirrored"}, {"distractors", a.distractors}, {"seed", a.seed + 1},
                      {"replan_steps", 5}}},
      {"diagnostics", {{"frames", diagnostic_frames(a.quick)}, {"episodes_per_color", diagnostic_episodes_per_color(a.quick)},
                       {"layout", "mirrored"}, {"seed", a.seed + 2}}},
  };
}

void report_stage(const DemoArgs& a, const Paths& p, const nlohmann::json& timing) {
  std::vector<eval::EvalReport> reports;
  nlohmann::json doc;
  doc["protocol"] = protocol_json(a, p);
  doc["arms"] = {"Base", "Baseline", "FiberTune"};
  for (const auto& arm : kArms) {
    const auto path = p.eval(arm) / "eval.json";
    reports.push_back(eval::EvalReport::from_json(demo::read_json_or_empty(path), path.string()));
    doc["eval"][arm] = reports.back().to_json();
    doc["diagnostics"][arm] = demo::read_json_or_empty(p.diagnostics(arm));
  }
  doc["paired"] = paired_json(reports[1], reports[2]);
  for (const auto& v : kVariants) doc["training"][v] = read_metrics(p.run(v));
  doc["timing"] = timing;
  doc["comparison_table"] = eval::comparison_table(reports, {"Base", "Baseline", "FiberTune"});
  write_file_atomically(p.dir / "report.json", doc.dump(2) + "\n");
  write_file_atomically(p.dir / "report.md", report::demo_report_markdown(doc));
  write_file_atomically(p.dir / "report.html", report::demo_report_html(doc));
  std::cout << "\n" << report::demo_report_summary(doc);
}

void run_demo(DemoArgs a) {
  if (a.quick) {
    a.episodes = std::min<int64_t>(a.episodes, 6);
    a.steps = a.steps > 0 ? a.steps : 20;
    a.trials_per_color = std::min(a.trials_per_color, 1);
  }
  check(a.episodes >= 3, "demo: --episodes must be >= 3 (one per training colour), got ", a.episodes);
  check(a.trials_per_color >= 1, "demo: --trials-per-color must be >= 1");
  Paths p;
  p.dir = fs::absolute(a.out);
  p.base = a.base.empty() ? asset_path("pi05_mini_sim_base/config.json").parent_path() : fs::absolute(a.base);
  p.teacher = a.teacher.empty() ? asset_path("radio_tiny_sim.safetensors") : fs::absolute(a.teacher);
  fs::create_directories(p.dir / "logs");
  if (!fs::exists(p.config())) write_file_atomically(p.config(), kDemoConfigToml);
  const auto start = std::chrono::steady_clock::now();
  nlohmann::json timing;
  const auto timed = [&](const char* name, const std::function<void()>& stage) {
    const auto t0 = std::chrono::steady_clock::now();
    stage();
    timing[name] = demo::seconds_since(t0);
  };
  timed("record_s", [&] { record_stage(a, p); });
  timed("train_s", [&] { train_stage(a, p); });
  timed("eval_s", [&] { eval_stage(a, p); });
  timed("diagnose_s", [&] { diagnose_stage(a, p); });
  timing["total_s"] = demo::seconds_since(start);
  report_stage(a, p, timing);
  std::printf("demo: done in %.0f s; report in %s (and report.html)\n", demo::seconds_since(start),
              (p.dir / "report.md").c_str());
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
  auto* d = app.add_subcommand("demo", "Fine-tune the shipped base with Baseline and FiberTune and compare them");
  d->add_option("--out", args.out, "Output folder (reused and resumed when it exists)")->capture_default_str();
  d->add_option("--episodes", args.episodes, "Target demonstrations to record (colours in turn)")->capture_default_str();
  d->add_option("--steps", args.steps, "Optimiser steps per arm (0: the config's)")->capture_default_str();
  d->add_option("--trials-per-color", args.trials_per_color, "Evaluation trials per block colour")
      ->capture_default_str();
  d->add_option("--distractors", args.distractors, "Distractor cubes in the evaluation scenes")->capture_default_str();
  d->add_option("--seed", args.seed, "Base seed of the recorded and evaluated episodes")->capture_default_str();
  d->add_option("--set", args.sets, "Training override KEY=VALUE (repeatable), e.g. --set optim.lr=1e-4");
  d->add_option("--base", args.base, "Base policy folder (default: the shipped assets/pi05_mini_sim_base)");
  d->add_option("--teacher", args.teacher, "Teacher weights (default: the shipped assets/radio_tiny_sim.safetensors)");
  d->add_option("--renderer", args.renderer, "osmesa or egl")->capture_default_str();
  d->add_flag("--quick", args.quick, "A smoke run of every stage: 6 episodes, 20 steps, 1 trial per colour");
  d->require_subcommand(0, 1);
  register_demo_pretrain(*d, action);
  d->callback([&action, d] {
    if (d->get_subcommands().empty()) action = [] { run_demo(args); };
  });
}

}  // namespace fibertune::cli
