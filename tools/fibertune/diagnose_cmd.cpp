// `fibertune diagnose`: the paper's representation diagnostics for dumped features.
#include <cstdio>
#include <string>

#include <nlohmann/json.hpp>

#include "commands.h"
#include "core/error.h"
#include "diagnostics/cross_fit.h"
#include "tensor_dump.h"

namespace fibertune::cli {
namespace {

struct DiagnoseSettings {
  std::string features;
  bool json = false;
  std::string ridge_scale = "relative";
  DiagnosticOptions options;
};

RidgeScale parse_ridge_scale(const std::string& name) {
  if (name == "relative") return RidgeScale::kRelative;
  if (name == "absolute") return RidgeScale::kAbsolute;
  fail("diagnose: --probe-ridge-scale '", name, "' (expected relative or absolute)");
}

void run_diagnose(DiagnoseSettings s) {
  s.options.ridge_scale = parse_ridge_scale(s.ridge_scale);
  const TensorDump dump(s.features);
  const auto tokens = dump.get("in.tokens", {-1, -1, -1}, "[N, T, d]");
  const int64_t n = tokens.size(0), t = tokens.size(1);
  const auto teacher = dump.get("in.teacher", {n, t, -1}, "[N, T, d_t]").to(tokens.scalar_type());
  const auto actions = dump.get("in.actions", {n, -1}, "[N, k]").to(tokens.scalar_type());
  const auto r = compute_diagnostics(tokens, teacher, actions, s.options);
  const nlohmann::ordered_json j = {
      {"residual_cka", r.residual_cka},
      {"residual_effective_rank", r.residual_effective_rank},
      {"full_token_cka", r.full_token_cka},
      {"full_token_effective_rank", r.full_token_effective_rank},
      {"h_shape", r.h_shape},
      {"probe_r2", r.probe_r2},
  };
  if (s.json) {
    auto with_settings = j;
    with_settings["settings"] = {{"folds", s.options.folds},
                                 {"eta", s.options.eta},
                                 {"probe_ridge", s.options.ridge},
                                 {"probe_ridge_scale", s.ridge_scale}};
    std::printf("%s\n", with_settings.dump().c_str());
    return;
  }
  std::printf("samples N = %lld, tokens T = %lld, probe folds = %lld, probe ridge = %g (%s)\n",
              static_cast<long long>(n), static_cast<long long>(t), static_cast<long long>(s.options.folds),
              s.options.ridge, s.ridge_scale.c_str());
  for (const auto& [key, value] : j.items()) std::printf("  %-26s %.6g\n", key.c_str(), value.get<double>());
}

}  // namespace

void register_diagnose(CLI::App& app, Action& action) {
  static DiagnoseSettings s;
  auto* sub = app.add_subcommand("diagnose",
                                 "Residual CKA, effective rank and probe R^2 of dumped features "
                                 "(in.tokens [N,T,d], in.teacher [N,T,d_t], in.actions [N,k])");
  sub->add_option("--features", s.features, "safetensors file with the features")->required();
  sub->add_flag("--json", s.json, "Print one JSON object instead of a table");
  sub->add_option("--folds", s.options.folds, "Cross-fit folds of the diagnostic probe (1: in-sample)")
      ->check(CLI::PositiveNumber)->capture_default_str();
  sub->add_option("--eta", s.options.eta, "Ridge eta of the residual filter")->capture_default_str();
  sub->add_option("--probe-ridge", s.options.ridge,
                  "Ridge of the diagnostic probe (relative: delta = value * tr(S_rr) / d; absolute: delta = value)")
      ->check(CLI::NonNegativeNumber)->capture_default_str();
  sub->add_option("--probe-ridge-scale", s.ridge_scale, "relative or absolute")->capture_default_str();
  sub->callback([&action] { action = [] { run_diagnose(s); }; });
}

}  // namespace fibertune::cli
