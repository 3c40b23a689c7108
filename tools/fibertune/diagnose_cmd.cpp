// `fibertune diagnose`: the paper's representation diagnostics for dumped features.
#include <cstdio>
#include <string>

#include <nlohmann/json.hpp>

#include "commands.h"
#include "diagnostics/cross_fit.h"
#include "tensor_dump.h"

namespace fibertune::cli {
namespace {

struct DiagnoseSettings {
  std::string features;
  bool json = false;
  DiagnosticOptions options;
};

void run_diagnose(const DiagnoseSettings& s) {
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
    std::printf("%s\n", j.dump().c_str());
    return;
  }
  std::printf("samples N = %lld, tokens T = %lld, probe folds = %lld\n", static_cast<long long>(n),
              static_cast<long long>(t), static_cast<long long>(s.options.folds));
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
  sub->callback([&action] { action = [] { run_diagnose(s); }; });
}

}  // namespace fibertune::cli
