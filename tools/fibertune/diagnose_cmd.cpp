// `fibertune diagnose`: the paper's representation diagnostics (Section 4.4, Table 3), for
// dumped features (--features) or for a checkpoint's hooked tokens on dataset frames
// (--checkpoint with --dataset), with the colour decodability of the tokens and the teacher's.
#include <cstdio>
#include <optional>
#include <string>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "commands.h"
#include "core/atomic_file.h"
#include "core/error.h"
#include "diagnostics/cross_fit.h"
#include "eval/features.h"
#include "nn/tensor_file.h"
#include "tensor_dump.h"

namespace fibertune::cli {
namespace {

struct DiagnoseSettings {
  std::string features;
  std::string checkpoint;
  std::string dataset;
  std::string dump;
  std::string json_out;
  bool json = false;
  std::string ridge_scale = "relative";
  DiagnosticOptions options;
  eval::FeatureOptions extract;
};

RidgeScale parse_ridge_scale(const std::string& name) {
  if (name == "relative") return RidgeScale::kRelative;
  if (name == "absolute") return RidgeScale::kAbsolute;
  fail("diagnose: --probe-ridge-scale '", name, "' (expected relative or absolute)");
}

// --features FILE: tokens, teacher and actions as another stack dumped them.
eval::FeatureSet read_features(const std::string& path) {
  const TensorDump dump(path);
  eval::FeatureSet f;
  f.tokens = dump.get("in.tokens", {-1, -1, -1}, "[N, T, d]");
  const int64_t n = f.tokens.size(0), t = f.tokens.size(1);
  f.teacher = dump.get("in.teacher", {n, t, -1}, "[N, T, d_t]").to(f.tokens.scalar_type());
  f.actions = dump.get("in.actions", {n, -1}, "[N, k]").to(f.tokens.scalar_type());
  return f;
}

// Colour decodability from each channel's maximum over a frame's tokens [N, d]: the block is a
// few pixels of one patch, wherever it is, which a mean over tokens would dilute and which
// flattened tokens [N, T d] would spread over more dimensions than there are frames.
nlohmann::ordered_json decodability_json(const eval::FeatureSet& f, const DiagnoseSettings& s) {
  const auto pooled = [](const torch::Tensor& x) { return std::get<0>(x.max(1)); };
  const auto folds = std::max<int64_t>(2, s.options.folds);
  const auto tokens = linear_decodability(pooled(f.tokens), f.colors, folds, s.options.ridge, s.options.ridge_scale);
  const auto teacher = linear_decodability(pooled(f.teacher), f.colors, folds, s.options.ridge, s.options.ridge_scale);
  auto per_class = nlohmann::ordered_json::object();
  for (size_t c = 0; c < f.color_names.size(); ++c)
    per_class[f.color_names[c]] = f.colors.eq(static_cast<int64_t>(c)).sum().item<int64_t>();
  return {{"tokens", tokens.accuracy}, {"teacher", teacher.accuracy},  {"chance", tokens.chance},
          {"samples", tokens.samples}, {"pooling", "max over tokens"}, {"frames_per_color", per_class}};
}

void write_dump(const std::string& path, const eval::FeatureSet& f) {
  std::vector<std::pair<std::string, torch::Tensor>> items = {
      {"in.tokens", f.tokens}, {"in.teacher", f.teacher}, {"in.actions", f.actions}};
  if (f.colors.defined()) items.push_back({"in.colors", f.colors});
  if (f.frames.defined()) items.push_back({"in.frames", f.frames});
  save_tensors(path, items);
}

void run_diagnose(DiagnoseSettings s) {
  s.options.ridge_scale = parse_ridge_scale(s.ridge_scale);
  check(s.features.empty() != s.checkpoint.empty(), "diagnose: give --features FILE or --checkpoint RUN, not both");
  check(s.checkpoint.empty() || !s.dataset.empty(), "diagnose: --checkpoint needs --dataset DIR (the frames to read)");
  const eval::FeatureSet f =
      s.checkpoint.empty() ? read_features(s.features) : eval::extract_features(s.checkpoint, s.dataset, s.extract);
  if (!s.dump.empty()) write_dump(s.dump, f);
  const auto r = compute_diagnostics(f.tokens, f.teacher, f.actions, s.options);
  nlohmann::ordered_json j = {
      {"residual_cka", r.residual_cka},
      {"residual_effective_rank", r.residual_effective_rank},
      {"full_token_cka", r.full_token_cka},
      {"full_token_effective_rank", r.full_token_effective_rank},
      {"h_shape", r.h_shape},
      {"probe_r2", r.probe_r2},
  };
  std::optional<nlohmann::ordered_json> colors;
  if (f.colors.defined() && f.colors.ge(0).sum().item<int64_t>() >= 2) colors = decodability_json(f, s);
  const int64_t n = f.tokens.size(0), t = f.tokens.size(1);
  if (s.json || !s.json_out.empty()) {
    auto out = j;
    if (colors) out["color_decodability"] = *colors;
    out["samples"] = n;
    out["tokens"] = t;
    out["settings"] = {{"folds", s.options.folds},
                       {"eta", s.options.eta},
                       {"probe_ridge", s.options.ridge},
                       {"probe_ridge_scale", s.ridge_scale}};
    if (!s.json_out.empty()) write_file_atomically(s.json_out, out.dump(2) + "\n");
    if (s.json) fmt::print("{}\n", out.dump());
    return;
  }
  fmt::print("samples N = {}, tokens T = {}, probe folds = {}, probe ridge = {:g} ({})\n", static_cast<long long>(n),
             static_cast<long long>(t), static_cast<long long>(s.options.folds), s.options.ridge, s.ridge_scale);
  for (const auto& [key, value] : j.items()) fmt::print("  {:<26} {:.6g}\n", key, value.get<double>());
  if (colors) {
    fmt::print("  colour decodability (linear probe on the tokens' max over positions, {} frames, chance {:.3f}):\n",
               static_cast<long long>((*colors)["samples"].get<int64_t>()), (*colors)["chance"].get<double>());
    fmt::print("    {:<24} {:.3f}\n    {:<24} {:.3f}\n", "policy tokens", (*colors)["tokens"].get<double>(),
               "teacher tokens", (*colors)["teacher"].get<double>());
  }
}

}  // namespace

void register_diagnose(CLI::App& app, Action& action) {
  static DiagnoseSettings s;
  s.extract.colors = {"yellow", "orange", "purple", "green", "red", "blue", "cyan", "pink"};
  auto* sub = app.add_subcommand("diagnose",
                                 "Residual CKA, effective rank, probe R^2 and colour decodability of dumped "
                                 "features (in.tokens [N,T,d], in.teacher [N,T,d_t], in.actions [N,k]) or of a "
                                 "checkpoint's hooked tokens on dataset frames");
  sub->add_option("--features", s.features, "safetensors file with the features");
  sub->add_option("--checkpoint", s.checkpoint,
                  "a training run or checkpoint (RUN, RUN/checkpoints/N), a policy folder, or a LeRobot policy "
                  "folder (normalised with --dataset's meta/stats.json)");
  sub->add_option("--dataset", s.dataset, "with --checkpoint: the LeRobot dataset whose frames to read");
  sub->add_option("--episodes", s.extract.episodes, "with --checkpoint: dataset episodes (default: all)")
      ->delimiter(',');
  sub->add_option("--max-frames", s.extract.max_frames, "with --checkpoint: frames kept, evenly spaced")
      ->capture_default_str();
  sub->add_option("--hook-layer", s.extract.hook.layer, "with --checkpoint: layer (-1: the policy's default)")
      ->capture_default_str();
  sub->add_option("--hook-camera", s.extract.hook.camera, "with --checkpoint: camera slot")->capture_default_str();
  sub->add_option("--teacher", s.extract.teacher.name, "with --checkpoint: teacher (radio-l, radio-tiny)")
      ->capture_default_str();
  sub->add_option("--teacher-weights", s.extract.teacher.weights,
                  "with --checkpoint: the teacher's safetensors (empty: random weights, a plumbing check)");
  sub->add_option("--teacher-size", s.extract.teacher.image_size, "with --checkpoint: teacher input side (0: auto)")
      ->capture_default_str();
  sub->add_option("--colors", s.extract.colors, "with --checkpoint: colour words to find in the tasks")->delimiter(',');
  sub->add_option("--prompt", s.extract.prompt,
                  "with --checkpoint: the instruction the policy reads instead of each frame's task (labels still "
                  "come from the task)");
  sub->add_option("--device", s.extract.device, "with --checkpoint: cpu, cuda, cuda:N")->capture_default_str();
  sub->add_option("--dump", s.dump, "write the features (in.tokens, in.teacher, in.actions, in.colors) here");
  sub->add_flag("--json", s.json, "Print one JSON object instead of a table");
  sub->add_option("--json-out", s.json_out, "Write the JSON object to this file (atomically) instead of a table");
  sub->add_option("--folds", s.options.folds, "Cross-fit folds of the diagnostic probe (1: in-sample)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  sub->add_option("--eta", s.options.eta, "Ridge eta of the residual filter")->capture_default_str();
  sub->add_option("--probe-ridge", s.options.ridge,
                  "Ridge of the diagnostic probe (relative: delta = value * tr(S_rr) / d; absolute: delta = value)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  sub->add_option("--probe-ridge-scale", s.ridge_scale, "relative or absolute")->capture_default_str();
  sub->callback([&action] { action = [] { run_diagnose(s); }; });
}

}  // namespace fibertune::cli
