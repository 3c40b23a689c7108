#include "experiment.h"

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iostream>
#include <iterator>
#include <map>
#include <thread>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "core/assets.h"
#include "core/atomic_file.h"
#include "core/error.h"
#include "demo_config.h"
#include "demo_stages.h"
#include "eval/compare.h"
#include "objective/variant.h"
#include "report/experiment_report.h"
#include "train/train_config.h"

namespace fibertune::cli::experiment {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

const std::vector<std::string> kTrainColors = {"yellow", "orange", "purple"};
// The target task's placement: the block where the base learned to grasp it, the box where it
// never placed one (sim::Layout::kNearBox).
const std::string kTargetLayout = "near-box";
const std::vector<std::string> kEvalColors = {"yellow", "orange", "purple", "green"};
const std::vector<std::string> kHeldOut = {"green"};
const char* const kStages[] = {"contact", "lift", "success"};
// The diagnostics' instruction: without a colour word, so that colour decodability measures what
// the hooked tokens took from the image (pi0.5's prefix attends both ways: the image tokens also
// see the prompt).
constexpr const char* kNeutralPrompt = "pick up the block and place it in the box";
// Many episodes with a few frames each: the cross-fit folds are contiguous, so with two
// episodes a colour each fold trained on one, and the colour probe learned that episode's
// scene (below chance for every policy; the teacher 0.17 where its own probe over independent
// scenes reads 0.44). With 8 a colour: the teacher 0.31, the base 0.19 (chance 0.14).
int64_t diagnostic_episodes_per_color(bool quick) { return quick ? 1 : 8; }
int64_t diagnostic_frames(bool quick) { return quick ? 32 : 256; }

// The shortest decimal that reads back as `v` (so that configs show 0.0125, not 0.012500000000000001).
std::string round_trip(double v) {
  for (int digits = 15; digits < 17; ++digits) {
    const auto s = fmt::format("{:.{}g}", v, digits);
    if (std::strtod(s.c_str(), nullptr) == v) return s;
  }
  return fmt::format("{:.17g}", v);
}

struct Paths {
  fs::path dir, base, teacher;
  fs::path config() const { return dir / "config.toml"; }
  static std::string seed_name(int s) { return "seed_" + std::to_string(s); }
  fs::path run(const std::string& arm, int s) const { return dir / "runs" / arm / seed_name(s); }
  fs::path eval(const std::string& arm, int s) const { return dir / "eval" / arm / seed_name(s); }
  fs::path diagnostics(const std::string& arm, int s) const {
    return arm == "base" ? dir / "diagnostics" / "base.json" : dir / "diagnostics" / arm / (seed_name(s) + ".json");
  }
  fs::path log(const std::string& name) const { return dir / "logs" / (name + ".log"); }
  fs::path checkpoint(const std::string& arm, int s) const { return arm == "base" ? base : run(arm, s); }
};

// What seed s (1-based) changes, identically for every arm: the flow noise and the data order
// of the fine-tune, and the evaluation episodes. Seed 1 is the config's own.
struct Seeding {
  uint64_t train, data, eval;
};
Seeding seeding(const Options& o, const TrainOptions& config, int s) {
  const auto k = static_cast<uint64_t>(s - 1);
  return {config.seed + k, config.data.loader.seed + k, o.seed + 1 + 1000 * k};
}

// The keys of every evaluated policy: the base, then the arms.
std::vector<std::string> eval_keys(const Options& o) {
  std::vector<std::string> keys = {"base"};
  for (const auto& a : o.arms) keys.push_back(a.key);
  return keys;
}

TrainOptions resolved_config(const Options& o, const Paths& p) {
  TrainOptions t;
  std::vector<ConfigSource> sources = {{ConfigSource::Kind::kFile, p.config().string()}};
  for (const auto& s : o.sets) sources.push_back({ConfigSource::Kind::kOverride, s});
  resolve_train_options(sources, t);
  if (o.steps > 0) t.steps = o.steps;
  return t;
}

// The metrics.jsonl lines of a run, as an array (unreadable lines skipped).
json read_metrics(const fs::path& run) {
  json rows = json::array();
  std::ifstream in(run / "metrics.jsonl");
  std::string line;
  while (std::getline(in, line)) {
    auto row = json::parse(line, nullptr, /*allow_exceptions=*/false);
    if (row.is_object()) rows.push_back(std::move(row));
  }
  return rows;
}

// ---- stages ---------------------------------------------------------------------------------

// The target task's demonstrations and the diagnostic frames, recorded side by side.
bool record_stage(const Options& o, const Paths& p) {
  std::vector<demo::Child> children;
  const auto record = [&](const std::string& name, std::vector<std::string> args) {
    if (fs::exists(p.dir / name / "meta" / "info.json")) {
      std::cout << o.command << ": reusing " << (p.dir / name).string() << "\n";
      return;
    }
    fs::remove_all(p.dir / name);
    args.insert(args.begin(), {"--threads", "1", "sim", "record", "--out", (p.dir / name).string(), "--layout",
                               kTargetLayout, "--renderer", o.renderer});
    children.push_back({"recording " + name, args, p.log("record_" + name)});
  };
  record("dataset", {"--episodes", std::to_string(o.episodes), "--colors", demo::comma_joined(kTrainColors),
                     "--distractors", "0,1", "--action-noise", "1.5", "--seed", std::to_string(o.seed)});
  const auto& every = demo::palette_names();
  record("diagnostic",
         {"--episodes", std::to_string(diagnostic_episodes_per_color(o.quick) * static_cast<int64_t>(every.size())),
          "--colors", demo::comma_joined(every), "--seed", std::to_string(o.seed + 2)});
  if (children.empty()) return false;
  std::cout << o.command << ": recording " << o.episodes << " target demonstrations (" << kTargetLayout << " layout, "
            << demo::comma_joined(kTrainColors) << ") and the diagnostic frames\n";
  demo::run_parallel(children, o.jobs, o.command);
  return true;
}

std::vector<std::string> train_overrides(const Options& o, const Paths& p, const TrainOptions& config, const Arm& arm,
                                         int s) {
  const auto seeds = seeding(o, config, s);
  std::vector<std::string> v;
  for (const auto& set : o.sets) v.push_back("--" + set);
  v.insert(v.end(),
           {"--train.output_dir=" + p.run(arm.key, s).string(), "--data.dataset=" + (p.dir / "dataset").string(),
            "--objective.variant=" + arm.variant, "--policy.pretrained=" + p.base.string(),
            "--teacher.weights=" + p.teacher.string(), "--train.seed=" + std::to_string(seeds.train),
            "--data.seed=" + std::to_string(seeds.data), "--train.steps=" + std::to_string(config.steps)});
  if (arm.aux_scale != 1) {
    const auto& schedule = config.objective.schedule;
    v.push_back("--objective.lambda_align=" + round_trip(schedule.lambda_align * arm.aux_scale));
    v.push_back("--objective.lambda_rank=" + round_trip(schedule.lambda_rank * arm.aux_scale));
  }
  return v;
}

bool run_finished(const fs::path& run, int64_t steps) {
  const auto rows = read_metrics(run);
  return !rows.empty() && rows.back().value("step", int64_t{-1}) + 1 >= steps &&
         fs::exists(run / "checkpoints" / "last");
}

bool train_stage(const Options& o, const Paths& p, const TrainOptions& config) {
  std::vector<demo::Child> children;
  for (int s = 1; s <= o.seeds; ++s)
    for (const auto& arm : o.arms) {
      if (run_finished(p.run(arm.key, s), config.steps)) continue;
      std::vector<std::string> args = {"--threads", "1", "train", "--config", p.config().string()};
      const auto v = train_overrides(o, p, config, arm, s);
      args.insert(args.end(), v.begin(), v.end());
      children.push_back({"training " + arm.key + " seed " + std::to_string(s), args,
                          p.log("train_" + arm.key + "_" + Paths::seed_name(s))});
    }
  if (children.empty()) return false;
  std::cout << o.command << ": fine-tuning the base " << children.size() << " times (" << o.arms.size() << " arms x "
            << o.seeds << " seed(s), " << config.steps << " steps each)\n";
  demo::run_parallel(children, o.jobs, o.command);
  return true;
}

bool eval_stage(const Options& o, const Paths& p, const TrainOptions& config) {
  std::vector<demo::Child> children;
  for (int s = 1; s <= o.seeds; ++s)
    for (const auto& key : eval_keys(o)) {
      if (fs::exists(p.eval(key, s) / "eval.json")) continue;
      std::vector<std::string> args = {"--threads",
                                       "1",
                                       "eval",
                                       "--checkpoint",
                                       p.checkpoint(key, s).string(),
                                       "--trials-per-color",
                                       std::to_string(o.trials_per_color),
                                       "--colors",
                                       demo::comma_joined(kEvalColors),
                                       "--held-out",
                                       demo::comma_joined(kHeldOut),
                                       "--layout",
                                       kTargetLayout,
                                       "--distractors",
                                       std::to_string(o.distractors),
                                       "--seed",
                                       std::to_string(seeding(o, config, s).eval),
                                       "--videos",
                                       s == 1 && !o.quick ? "2" : "0",
                                       "--renderer",
                                       o.renderer,
                                       "--out",
                                       p.eval(key, s).string()};
      for (auto& a : demo::execution_args()) args.push_back(std::move(a));
      children.push_back({"evaluating " + key + " seed " + std::to_string(s), std::move(args),
                          p.log("eval_" + key + "_" + Paths::seed_name(s))});
    }
  if (children.empty()) return false;
  std::cout << o.command << ": evaluating the base and every run on " << o.trials_per_color
            << " paired trials per colour and seed (" << kTargetLayout << " layout, green held out)\n";
  demo::run_parallel(children, o.jobs, o.command);
  return true;
}

bool diagnose_stage(const Options& o, const Paths& p) {
  std::vector<demo::Child> children;
  for (int s = 1; s <= o.seeds; ++s)
    for (const auto& key : eval_keys(o)) {
      if ((key == "base" && s > 1) || fs::exists(p.diagnostics(key, s))) continue;
      fs::create_directories(p.diagnostics(key, s).parent_path());
      children.push_back({"diagnosing " + key + (key == "base" ? "" : " seed " + std::to_string(s)),
                          {"--threads", "1", "diagnose", "--checkpoint", p.checkpoint(key, s).string(), "--dataset",
                           (p.dir / "diagnostic").string(), "--max-frames", std::to_string(diagnostic_frames(o.quick)),
                           "--teacher-weights", p.teacher.string(), "--prompt", kNeutralPrompt, "--json-out",
                           p.diagnostics(key, s).string()},
                          p.log("diagnose_" + key + (key == "base" ? "" : "_" + Paths::seed_name(s)))});
    }
  if (children.empty()) return false;
  std::cout << o.command << ": diagnostics of the hooked tokens on " << diagnostic_frames(o.quick)
            << " frames of every colour\n";
  demo::run_parallel(children, o.jobs, o.command);
  return true;
}

// ---- the report's JSON ----------------------------------------------------------------------

// Every arm's per-seed evaluations, in seed order.
std::map<std::string, std::vector<eval::EvalReport>> read_evaluations(const Options& o, const Paths& p) {
  std::map<std::string, std::vector<eval::EvalReport>> out;
  for (const auto& key : eval_keys(o))
    for (int s = 1; s <= o.seeds; ++s) {
      const auto path = p.eval(key, s) / "eval.json";
      check(fs::exists(path), o.command, ": ", path.string(), " is missing (its evaluation did not finish)");
      out[key].push_back(eval::EvalReport::from_json(demo::read_json_or_empty(path), path.string()));
    }
  return out;
}

// second - first over the paired trials of every seed: pooled counts, Newcombe's interval and
// McNemar's exact p on the pooled pairs, and the seed-clustered bootstrap interval. "resolved"
// needs both intervals to exclude 0: Newcombe's ignores the seeds' spread, and the bootstrap is
// overconfident when few pairs disagree (no discordant pair gives it [0, 0]).
json paired_json(const std::vector<eval::EvalReport>& first, const std::vector<eval::EvalReport>& second) {
  const auto pooled_first = eval::pool_reports(first), pooled_second = eval::pool_reports(second);
  const std::vector<std::pair<std::string, std::vector<std::string>>> splits = {
      {"all", kEvalColors}, {"in_distribution", kTrainColors}, {"held_out", kHeldOut}};
  json out;
  for (const auto& [split, colors] : splits)
    for (const char* stage : kStages) {
      const auto c = eval::paired_counts(pooled_first, pooled_second, stage, colors);
      json j = {{"pairs", c.pairs}, {"only_first", c.only_first}, {"only_second", c.only_second}};
      if (c.pairs > 0) {
        std::vector<std::vector<eval::PairedOutcome>> per_seed;
        for (size_t s = 0; s < first.size(); ++s)
          per_seed.push_back(eval::paired_outcomes(first[s], second[s], stage, colors));
        const auto d = eval::paired_difference(c);
        const auto boot = eval::paired_bootstrap_interval(per_seed);
        j["difference"] = d.difference;
        j["newcombe95"] = {d.interval.lo, d.interval.hi};
        j["bootstrap95"] = {boot.lo, boot.hi};
        j["mcnemar_p"] = d.p_value;
        j["resolved"] = (boot.lo > 0 || boot.hi < 0) && d.resolved;
      }
      out[split][stage] = j;
    }
  return out;
}

// Each arm's logged rows averaged over its seeds at every step (the charts' curves).
json mean_curves(const std::vector<json>& runs) {
  std::map<int64_t, std::map<std::string, std::pair<double, int>>> sums;
  for (const auto& rows : runs)
    for (const auto& row : rows)
      for (const auto& [key, value] : row.items())
        if (key != "step" && value.is_number()) {
          auto& [sum, n] = sums[row.value("step", int64_t{0})][key];
          sum += value.get<double>();
          ++n;
        }
  json out = json::array();
  for (const auto& [step, keys] : sums) {
    json row = {{"step", step}};
    for (const auto& [key, sum_n] : keys) row[key] = sum_n.first / sum_n.second;
    out.push_back(row);
  }
  return out;
}

// Whether every arm of each seed logged the same batch_chain as Baseline at every step both
// logged: the controlled protocol's identical batches, checked rather than assumed.
json batch_check(const Options& o, const std::map<std::string, std::vector<json>>& metrics) {
  json out = {{"equal", true}, {"seeds", json::object()}};
  for (int s = 1; s <= o.seeds; ++s) {
    std::map<int64_t, std::string> reference;
    for (const auto& row : metrics.at("baseline")[static_cast<size_t>(s - 1)])
      if (row.contains("batch_chain") && row["batch_chain"].is_string())
        reference[row.value("step", int64_t{-1})] = row["batch_chain"].get<std::string>();
    json seed = json::object();
    for (const auto& arm : o.arms) {
      if (arm.key == "baseline") continue;
      int64_t compared = 0, mismatched = 0;
      for (const auto& row : metrics.at(arm.key)[static_cast<size_t>(s - 1)]) {
        const auto it = reference.find(row.value("step", int64_t{-1}));
        if (it == reference.end() || !row.contains("batch_chain")) continue;
        ++compared;
        mismatched += row["batch_chain"] != it->second;
      }
      const bool equal = compared > 0 && mismatched == 0;
      seed[arm.key] = {{"steps_compared", compared}, {"mismatched", mismatched}, {"equal", equal}};
      if (!equal) out["equal"] = false;
    }
    out["seeds"][Paths::seed_name(s)] = seed;
  }
  return out;
}

json protocol_json(const Options& o, const Paths& p, const TrainOptions& t) {
  const auto& sch = t.objective.schedule;
  json arms = json::array();
  for (const auto& a : o.arms) {
    const VariantSpec spec = variant_spec(parse_variant(a.variant));  // the coefficients the arm uses
    arms.push_back({{"key", a.key},
                    {"label", a.label},
                    {"variant", a.variant},
                    {"aux_scale", a.aux_scale},
                    {"lambda_align", spec.align ? sch.lambda_align * a.aux_scale : 0.0},
                    {"lambda_rank", spec.rank ? sch.lambda_rank * a.aux_scale : 0.0}});
  }
  return {
      {"command", o.command},
      {"base", p.base.string()},
      {"teacher", p.teacher.string()},
      {"seeds", o.seeds},
      {"arms", arms},
      {"target",
       {{"episodes", o.episodes},
        {"colors", kTrainColors},
        {"layout", kTargetLayout},
        {"distractors", {0, 1}},
        {"action_noise_deg", 1.5},
        {"seed", o.seed}}},
      {"training",
       {{"steps", t.steps},
        {"batch_size", t.data.loader.batch_size},
        {"peak_lr", t.schedule.peak_lr},
        {"decay_lr", t.schedule.decay_lr},
        {"warmup_steps", t.schedule.warmup_steps},
        {"lambda_align", sch.lambda_align},
        {"lambda_rank", sch.lambda_rank},
        {"aux_warmup_steps", sch.warmup_steps},
        {"seed", t.seed},
        {"data_seed", t.data.loader.seed}}},
      {"evaluation",
       {{"trials_per_color", o.trials_per_color},
        {"colors", kEvalColors},
        {"held_out", kHeldOut},
        {"layout", kTargetLayout},
        {"distractors", o.distractors},
        {"seed", o.seed + 1},
        {"replan_steps", demo::kReplanSteps},
        {"temporal_ensemble", demo::kTemporalEnsemble}}},
      {"diagnostics",
       {{"frames", diagnostic_frames(o.quick)},
        {"episodes_per_color", diagnostic_episodes_per_color(o.quick)},
        {"layout", kTargetLayout},
        {"seed", o.seed + 2}}},
      {"seeding", "seed s = 1.." + std::to_string(o.seeds) + " of every arm: train.seed " + std::to_string(t.seed) +
                      " + s - 1 (flow noise), data.seed " + std::to_string(t.data.loader.seed) +
                      " + s - 1 (batch order), evaluation seed " + std::to_string(o.seed + 1) + " + 1000 (s - 1)"},
  };
}

json report_doc(const Options& o, const Paths& p, const TrainOptions& config) {
  json doc;
  doc["protocol"] = protocol_json(o, p, config);
  doc["arms"] = json::array({{{"key", "base"}, {"label", "Base"}}});
  for (const auto& a : o.arms) doc["arms"].push_back({{"key", a.key}, {"label", a.label}});
  const auto evaluations = read_evaluations(o, p);
  std::map<std::string, std::vector<json>> metrics;
  for (const auto& key : eval_keys(o)) {
    const auto& per_seed = evaluations.at(key);
    doc["eval"][key] = eval::pool_reports(per_seed).to_json();
    for (size_t s = 0; s < per_seed.size(); ++s) {
      const auto j = per_seed[s].to_json();
      doc["eval_per_seed"][key].push_back(
          {{"seed", s + 1}, {"in_distribution", j["in_distribution"]}, {"held_out_pooled", j["held_out_pooled"]}});
    }
    for (int s = 1; s <= (key == "base" ? 1 : o.seeds); ++s)
      doc["diagnostics"][key].push_back(demo::read_json_or_empty(p.diagnostics(key, s)));
    if (key == "base") continue;
    for (int s = 1; s <= o.seeds; ++s) metrics[key].push_back(read_metrics(p.run(key, s)));
    doc["training"][key] = mean_curves(metrics[key]);
    doc["paired_vs_base"][key] = paired_json(evaluations.at("base"), per_seed);
    if (key != "baseline") doc["paired"][key] = paired_json(evaluations.at("baseline"), per_seed);
  }
  doc["batch_check"] = batch_check(o, metrics);
  return doc;
}

void write_report(const Options& o, const Paths& p, const TrainOptions& config, const json& timing) {
  auto doc = report_doc(o, p, config);
  doc["timing"] = timing;
  write_file_atomically(p.dir / "report.json", doc.dump(2) + "\n");
  write_file_atomically(p.dir / "report.md", report::experiment_report_markdown(doc));
  write_file_atomically(p.dir / "report.html", report::experiment_report_html(doc));
  std::cout << "\n" << report::experiment_report_summary(doc);
}

}  // namespace

void run(Options o) {
  if (o.quick) {
    o.episodes = std::min<int64_t>(o.episodes, 6);
    o.steps = o.steps > 0 ? o.steps : 20;
    o.trials_per_color = std::min(o.trials_per_color, 1);
  }
  check(o.episodes >= 3, o.command, ": --episodes must be >= 3 (one per training colour), got ", o.episodes);
  check(o.trials_per_color >= 1, o.command, ": --trials-per-color must be >= 1");
  check(o.seeds >= 1, o.command, ": --seeds must be >= 1, got ", o.seeds);
  if (o.jobs <= 0) o.jobs = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  Paths p;
  p.dir = fs::absolute(o.out);
  p.base = o.base.empty() ? asset_path("pi05_mini_sim_base/config.json").parent_path() : fs::absolute(o.base);
  p.teacher = o.teacher.empty() ? asset_path("radio_tiny_sim.safetensors") : fs::absolute(o.teacher);
  fs::create_directories(p.dir / "logs");
  if (!fs::exists(p.config())) {
    if (o.config.empty())
      write_file_atomically(p.config(), kDemoConfigToml);
    else {
      std::ifstream in(o.config);
      check(in.good(), o.command, ": --config ", o.config, ": cannot open");
      write_file_atomically(p.config(), std::string(std::istreambuf_iterator<char>(in), {}));
    }
  }
  const TrainOptions config = resolved_config(o, p);
  const auto start = std::chrono::steady_clock::now();
  // Each stage's wall time when it last did work, kept across reruns in DIR/timing.json.
  const fs::path timing_path = p.dir / "timing.json";
  json timing = demo::read_json_or_empty(timing_path);
  const auto timed = [&](const char* name, const std::function<bool()>& stage) {
    const auto t0 = std::chrono::steady_clock::now();
    if (!stage()) return;
    timing[name] = demo::seconds_since(t0);
    write_file_atomically(timing_path, timing.dump(2) + "\n");
  };
  timed("record_s", [&] { return record_stage(o, p); });
  timed("train_s", [&] { return train_stage(o, p, config); });
  timed("eval_s", [&] { return eval_stage(o, p, config); });
  timed("diagnose_s", [&] { return diagnose_stage(o, p); });
  double total = 0;
  for (const char* stage : {"record_s", "train_s", "eval_s", "diagnose_s"}) total += timing.value(stage, 0.0);
  timing["total_s"] = total;
  write_report(o, p, config, timing);
  fmt::print("{}: done in {:.0f} s; report in {} (and report.html)\n", o.command, demo::seconds_since(start),
             (p.dir / "report.md").string());
}

}  // namespace fibertune::cli::experiment
