// Hand-made report documents in the schema of report/experiment_report.h, shared by the
// report's text tests and its rendering test.
#pragma once

#include <nlohmann/json.hpp>

namespace fibertune::report::testdoc {

using nlohmann::json;

inline json counts(int trials, int contact, int lift, int success) {
  const auto stage = [&](int k) { return json{{"count", k}, {"rate", double(k) / trials}, {"wilson95", {0.1, 0.9}}}; };
  return {{"trials", trials}, {"contact", stage(contact)}, {"lift", stage(lift)}, {"success", stage(success)}};
}

inline json eval_report(int id_success, int green_success) {
  json e;
  e["per_condition"]["yellow"] = counts(4, 4, 3, id_success);
  e["per_condition"]["green"] = counts(4, 3, 2, green_success);
  e["in_distribution"] = counts(4, 4, 3, id_success);
  e["held_out_pooled"] = counts(4, 3, 2, green_success);
  return e;
}

inline json paired(double difference, double lo, double hi, double p, bool resolved) {
  return {
      {"pairs", 4},     {"difference", difference}, {"newcombe95", {lo - 0.05, hi + 0.05}}, {"bootstrap95", {lo, hi}},
      {"mcnemar_p", p}, {"resolved", resolved}};
}

inline json document() {
  json d;
  d["protocol"] = {
      {"command", "demo"},
      {"base", "assets/pi05_mini_sim_base"},
      {"teacher", "assets/radio_tiny_sim.safetensors"},
      {"seeds", 1},
      {"seeding", "seed s = 1..1"},
      {"arms",
       {{{"label", "Baseline"}, {"variant", "baseline"}},
        {{"label", "FiberTune"}, {"variant", "fibertune"}, {"lambda_align", 0.00625}, {"lambda_rank", 0.003125}}}},
      {"target", {{"episodes", 60}, {"colors", {"yellow"}}, {"layout", "mirrored"}, {"seed", 0}}},
      {"training", {{"steps", 3000}, {"batch_size", 8}, {"peak_lr", 1e-4}, {"decay_lr", 1e-5}}},
      {"evaluation",
       {{"trials_per_color", 4},
        {"colors", {"yellow", "green"}},
        {"held_out", {"green"}},
        {"layout", "mirrored"},
        {"distractors", 1},
        {"replan_steps", 5}}},
      {"diagnostics", {{"frames", 256}, {"episodes_per_color", 2}}}};
  d["arms"] = {{{"key", "base"}, {"label", "Base"}},
               {{"key", "baseline"}, {"label", "Baseline"}},
               {{"key", "fibertune"}, {"label", "FiberTune"}}};
  d["eval"] = {{"base", eval_report(1, 2)}, {"baseline", eval_report(3, 0)}, {"fibertune", eval_report(4, 1)}};
  auto& ft = d["paired"]["fibertune"];
  ft["in_distribution"]["success"] = paired(0.25, 0.05, 0.6, 0.03, true);
  ft["held_out"]["success"] = paired(0.25, -0.2, 0.6, 1.0, false);
  ft["in_distribution"]["contact"] = paired(-0.1, -0.2, -0.01, 0.12, true);
  d["paired_vs_base"]["baseline"]["held_out"]["success"] = paired(-0.5, -0.9, -0.1, 0.04, true);
  d["diagnostics"]["base"] = json::array({{{"residual_cka", 0.5},
                                           {"residual_effective_rank", 9.0},
                                           {"color_decodability", {{"tokens", 0.9}, {"chance", 0.125}}}}});
  d["diagnostics"]["baseline"] = json::array(
      {{{"residual_cka", 0.3}, {"residual_effective_rank", 6.0}, {"color_decodability", {{"tokens", 0.6}}}}});
  d["diagnostics"]["fibertune"] = json::array({{{"residual_cka", 0.4}, {"residual_effective_rank", 8.0}}});
  d["training"]["baseline"] = json::array({{{"step", 25}, {"task_loss", 0.5}}, {{"step", 50}, {"task_loss", 0.4}}});
  d["training"]["fibertune"] = json::array(
      {{{"step", 25}, {"task_loss", 0.5}, {"rho_aux", 0.04}, {"align_cosine", 0.2}, {"removed_energy", 0.1}},
       {{"step", 50}, {"task_loss", 0.41}, {"rho_aux", 0.05}, {"align_cosine", 0.3}, {"removed_energy", 0.12}}});
  d["batch_check"] = {{"equal", true}, {"seeds", {{"seed_1", {{"fibertune", {{"steps_compared", 2}}}}}}}};
  d["timing"] = {{"total_s", 600}};
  return d;
}

// Three seeds: per-seed diagnostics become mean ± sd, and the per-seed success table appears.
inline json three_seeds() {
  auto d = document();
  d["protocol"]["command"] = "compare";
  d["protocol"]["seeds"] = 3;
  d["diagnostics"]["baseline"] =
      json::array({{{"residual_cka", 0.2}}, {{"residual_cka", 0.3}}, {{"residual_cka", 0.4}}});
  d["diagnostics"]["fibertune"] =
      json::array({{{"residual_cka", 0.4}}, {{"residual_cka", 0.45}}, {{"residual_cka", 0.5}}});
  for (const char* arm : {"base", "baseline", "fibertune"})
    for (int s = 1; s <= 3; ++s)
      d["eval_per_seed"][arm].push_back(
          {{"seed", s}, {"in_distribution", counts(4, 4, 3, s)}, {"held_out_pooled", counts(4, 3, 2, 0)}});
  d["batch_check"]["equal"] = false;
  return d;
}

}  // namespace fibertune::report::testdoc
