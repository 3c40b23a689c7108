// The experiment report from small hand-made documents (one seed as the demo writes it, three
// as compare does): every section, the numbers where they belong, "no difference resolved"
// where an interval covers zero, and charts that draw.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <string>

#include <nlohmann/json.hpp>

#include "report/experiment_report.h"
#include "report/svg_chart.h"

namespace fibertune::report {
namespace {

using nlohmann::json;

json counts(int trials, int contact, int lift, int success) {
  const auto stage = [&](int k) { return json{{"count", k}, {"rate", double(k) / trials}, {"wilson95", {0.1, 0.9}}}; };
  return {{"trials", trials}, {"contact", stage(contact)}, {"lift", stage(lift)}, {"success", stage(success)}};
}

json eval_report(int id_success, int green_success) {
  json e;
  e["per_condition"]["yellow"] = counts(4, 4, 3, id_success);
  e["per_condition"]["green"] = counts(4, 3, 2, green_success);
  e["in_distribution"] = counts(4, 4, 3, id_success);
  e["held_out_pooled"] = counts(4, 3, 2, green_success);
  return e;
}

json paired(double difference, double lo, double hi, double p, bool resolved) {
  return {{"pairs", 4}, {"difference", difference}, {"newcombe95", {lo - 0.05, hi + 0.05}},
          {"bootstrap95", {lo, hi}}, {"mcnemar_p", p}, {"resolved", resolved}};
}

json document() {
  json d;
  d["protocol"] = {{"command", "demo"},
                   {"base", "assets/pi05_mini_sim_base"},
                   {"teacher", "assets/radio_tiny_sim.safetensors"},
                   {"seeds", 1},
                   {"seeding", "seed s = 1..1"},
                   {"arms", {{{"label", "Baseline"}, {"variant", "baseline"}},
                             {{"label", "FiberTune"}, {"variant", "fibertune"}, {"lambda_align", 0.00625},
                              {"lambda_rank", 0.003125}}}},
                   {"target", {{"episodes", 60}, {"colors", {"yellow"}}, {"layout", "mirrored"}, {"seed", 0}}},
                   {"training", {{"steps", 3000}, {"batch_size", 8}, {"peak_lr", 1e-4}, {"decay_lr", 1e-5}}},
                   {"evaluation", {{"trials_per_color", 4}, {"colors", {"yellow", "green"}}, {"held_out", {"green"}},
                                   {"layout", "mirrored"}, {"distractors", 1}, {"replan_steps", 5}}},
                   {"diagnostics", {{"frames", 256}, {"episodes_per_color", 2}}}};
  d["arms"] = {{{"key", "base"}, {"label", "Base"}}, {{"key", "baseline"}, {"label", "Baseline"}},
               {{"key", "fibertune"}, {"label", "FiberTune"}}};
  d["eval"] = {{"base", eval_report(1, 2)}, {"baseline", eval_report(3, 0)}, {"fibertune", eval_report(4, 1)}};
  auto& ft = d["paired"]["fibertune"];
  ft["in_distribution"]["success"] = paired(0.25, 0.05, 0.6, 0.03, true);
  ft["held_out"]["success"] = paired(0.25, -0.2, 0.6, 1.0, false);
  ft["in_distribution"]["contact"] = paired(-0.1, -0.2, -0.01, 0.12, true);
  d["paired_vs_base"]["baseline"]["held_out"]["success"] = paired(-0.5, -0.9, -0.1, 0.04, true);
  d["diagnostics"]["base"] = json::array({{{"residual_cka", 0.5}, {"residual_effective_rank", 9.0},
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
json three_seeds() {
  auto d = document();
  d["protocol"]["command"] = "compare";
  d["protocol"]["seeds"] = 3;
  d["diagnostics"]["baseline"] = json::array({{{"residual_cka", 0.2}}, {{"residual_cka", 0.3}}, {{"residual_cka", 0.4}}});
  for (const char* arm : {"base", "baseline", "fibertune"})
    for (int s = 1; s <= 3; ++s)
      d["eval_per_seed"][arm].push_back(
          {{"seed", s}, {"in_distribution", counts(4, 4, 3, s)}, {"held_out_pooled", counts(4, 3, 2, 0)}});
  d["batch_check"]["equal"] = false;
  return d;
}

TEST(ExperimentReport, MarkdownStatesProtocolPremiseBehaviourAndDiagnostics) {
  const auto md = experiment_report_markdown(document());
  const auto protocol = md.find("## Protocol"), premise = md.find("## Does the setting"),
             behaviour = md.find("## Behaviour"), diagnostics = md.find("## Representation diagnostics");
  ASSERT_NE(protocol, std::string::npos);
  EXPECT_LT(protocol, premise);
  EXPECT_LT(premise, behaviour);
  EXPECT_LT(behaviour, diagnostics);
  // The premise is answered from the numbers: decodability and CKA fell, the rank fell.
  EXPECT_NE(md.find("lowered the colour decodability of the hooked tokens (chance 0.125) from 0.900 (base) to 0.600"),
            std::string::npos)
      << md;
  EXPECT_NE(md.find("lowered the residual effective rank from 9.000 (base) to 6.000"), std::string::npos) << md;
  EXPECT_NE(md.find("Baseline - base -50.0 pp, bootstrap [-90.0, -10.0]"), std::string::npos) << md;
  // Cells: counts with intervals, paired differences, and the unresolved one said so.
  EXPECT_NE(md.find("4/4 (100.0%) [10.0, 90.0]"), std::string::npos) << md;
  EXPECT_NE(md.find("+25.0 pp, bootstrap [+5.0, +60.0], Newcombe [+0.0, +65.0], p = 0.03 |"), std::string::npos) << md;
  EXPECT_NE(md.find("+25.0 pp, bootstrap [-20.0, +60.0], Newcombe [-25.0, +65.0], p = 1: no difference resolved"),
            std::string::npos)
      << md;
  EXPECT_NE(md.find("-10.0 pp, bootstrap [-20.0, -1.0], Newcombe [-25.0, +4.0], p = 0.12: borderline"),
            std::string::npos)
      << md;
  EXPECT_NE(md.find("| FiberTune - Baseline |"), std::string::npos) << md;
  EXPECT_NE(md.find("green (held out)"), std::string::npos);
  EXPECT_NE(md.find("FiberTune (fibertune, lambda_align 0.00625, lambda_rank 0.003125)"), std::string::npos) << md;
  // A diagnostic not measured for an arm is a dash, never a made-up number.
  EXPECT_NE(md.find("| colour decodability (linear probe, all hues) | 0.900 | 0.600 | - |"), std::string::npos) << md;
  EXPECT_NE(md.find("One seed"), std::string::npos);
  EXPECT_NE(md.find("fibertune compare --seeds 8"), std::string::npos);
  EXPECT_NE(md.find("Identical batches across arms: verified"), std::string::npos) << md;
  EXPECT_EQ(md.find("per seed"), std::string::npos);
}

TEST(ExperimentReport, SeveralSeedsGiveMeansAndAPerSeedTable) {
  const auto md = experiment_report_markdown(three_seeds());
  EXPECT_NE(md.find("fibertune compare: 2 arms x 3 seeds"), std::string::npos) << md;
  EXPECT_NE(md.find("0.3 ± 0.1"), std::string::npos) << md;  // residual CKA over the three seeds
  EXPECT_NE(md.find("### task success per seed"), std::string::npos) << md;
  EXPECT_NE(md.find("| 3 | 3/4 | 0/4 | 3/4 | 0/4 | 3/4 | 0/4 |"), std::string::npos) << md;
  EXPECT_NE(md.find("NOT verified"), std::string::npos) << md;
  EXPECT_EQ(md.find("One seed"), std::string::npos);
}

TEST(ExperimentReport, HtmlIsSelfContainedWithCharts) {
  const auto html = experiment_report_html(document());
  EXPECT_EQ(html.rfind("<!DOCTYPE html>", 0), 0u);
  EXPECT_EQ(html.find("<script"), std::string::npos);
  EXPECT_EQ(html.find("http://www.w3.org/2000/svg"), html.find("http://"));  // the only URL is the SVG namespace
  EXPECT_GE(std::count(html.begin(), html.end(), '<') , 100);
  for (const char* title : {"task loss", "rho_aux (aux pressure)", "alignment cosine reached",
                            "energy removed by the filter", "action probe MSE"})
    EXPECT_NE(html.find(title), std::string::npos) << title;
  EXPECT_NE(html.find("<polyline"), std::string::npos);
  EXPECT_NE(html.find("no difference resolved"), std::string::npos);
  const auto summary = experiment_report_summary(document());
  EXPECT_NE(summary.find("FiberTune: in-distribution success 4/4"), std::string::npos) << summary;
  EXPECT_NE(summary.find("FiberTune - Baseline, success: in-distribution +25.0 pp"), std::string::npos) << summary;
}

TEST(SvgChart, ScalesPointsIntoThePlotAndSaysWhenThereIsNoData) {
  Chart c;
  c.title = "loss <a&b>";
  c.series = {{"one", {{0, 1}, {10, 3}}}, {"two", {{5, std::nan("")}}}};
  const auto svg = svg_line_chart(c);
  EXPECT_NE(svg.find("loss &lt;a&amp;b&gt;"), std::string::npos);
  // x 0 -> the left edge (62), x 10 -> the right edge (520 - 16); y 3 -> the top (30).
  EXPECT_NE(svg.find("points=\"62.0,256.0 504.0,30.0 \""), std::string::npos) << svg;
  Chart empty;
  empty.series = {{"none", {}}};
  EXPECT_NE(svg_line_chart(empty).find("no data"), std::string::npos);
}

}  // namespace
}  // namespace fibertune::report
