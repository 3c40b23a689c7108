// The demo report from a small hand-made document: every section, the numbers where they
// belong, "no difference resolved" where an interval covers zero, and charts that draw.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <string>

#include <nlohmann/json.hpp>

#include "report/demo_report.h"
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

json document() {
  json d;
  d["protocol"] = {{"base", "assets/pi05_mini_sim_base"},
                   {"teacher", "assets/radio_tiny_sim.safetensors"},
                   {"target", {{"episodes", 60}, {"colors", {"yellow"}}, {"layout", "mirrored"}, {"seed", 0}}},
                   {"training", {{"steps", 3000}, {"batch_size", 8}, {"peak_lr", 1e-4}, {"decay_lr", 1e-5},
                                 {"lambda_align", 0.0125}, {"lambda_rank", 0.00625}}},
                   {"evaluation", {{"trials_per_color", 4}, {"colors", {"yellow", "green"}}, {"layout", "mirrored"},
                                   {"distractors", 1}, {"replan_steps", 5}}},
                   {"diagnostics", {{"frames", 256}, {"episodes_per_color", 2}}}};
  d["eval"] = {{"base", eval_report(1, 2)}, {"baseline", eval_report(3, 0)}, {"fibertune", eval_report(4, 1)}};
  json resolved = {{"pairs", 4}, {"difference", 0.25}, {"newcombe95", {0.05, 0.6}}, {"mcnemar_p", 0.03}, {"resolved", true}};
  json open = {{"pairs", 4}, {"difference", 0.25}, {"newcombe95", {-0.2, 0.6}}, {"mcnemar_p", 1.0}, {"resolved", false}};
  json borderline = {{"pairs", 4}, {"difference", -0.1}, {"newcombe95", {-0.2, -0.01}}, {"mcnemar_p", 0.12}, {"resolved", true}};
  d["paired"]["in_distribution"]["success"] = resolved;
  d["paired"]["held_out"]["success"] = open;
  d["paired"]["in_distribution"]["contact"] = borderline;
  d["diagnostics"]["base"] = {{"residual_cka", 0.5}, {"residual_effective_rank", 9.0},
                               {"color_decodability", {{"tokens", 0.9}, {"chance", 0.125}}}};
  d["diagnostics"]["baseline"] = {{"residual_cka", 0.3}, {"residual_effective_rank", 6.0}, {"color_decodability", {{"tokens", 0.6}}}};
  d["diagnostics"]["fibertune"] = {{"residual_cka", 0.4}, {"residual_effective_rank", 8.0}};
  d["training"]["baseline"] = json::array({{{"step", 25}, {"task_loss", 0.5}}, {{"step", 50}, {"task_loss", 0.4}}});
  d["training"]["fibertune"] = json::array(
      {{{"step", 25}, {"task_loss", 0.5}, {"rho_aux", 0.04}}, {{"step", 50}, {"task_loss", 0.41}, {"rho_aux", 0.05}}});
  d["timing"] = {{"total_s", 600}};
  return d;
}

TEST(DemoReport, MarkdownStatesProtocolPremiseBehaviourAndDiagnostics) {
  const auto md = demo_report_markdown(document());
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
  // Cells: counts with intervals, paired differences, and the unresolved one said so.
  EXPECT_NE(md.find("4/4 (100.0%) [10.0, 90.0]"), std::string::npos) << md;
  EXPECT_NE(md.find("+25.0 pp [+5.0, +60.0], p = 0.03 |"), std::string::npos) << md;
  EXPECT_NE(md.find("+25.0 pp [-20.0, +60.0], p = 1, no difference resolved"), std::string::npos) << md;
  EXPECT_NE(md.find("-10.0 pp [-20.0, -1.0], p = 0.12, borderline"), std::string::npos) << md;
  EXPECT_NE(md.find("green (held out)"), std::string::npos);
  // A diagnostic not measured for an arm is a dash, never a made-up number.
  EXPECT_NE(md.find("| colour decodability (linear probe, all hues) | 0.900 | 0.600 | - |"), std::string::npos) << md;
  EXPECT_NE(md.find("One seed"), std::string::npos);
}

TEST(DemoReport, HtmlIsSelfContainedWithCharts) {
  const auto html = demo_report_html(document());
  EXPECT_EQ(html.rfind("<!DOCTYPE html>", 0), 0u);
  EXPECT_EQ(html.find("<script"), std::string::npos);
  EXPECT_EQ(html.find("http://www.w3.org/2000/svg"), html.find("http://"));  // the only URL is the SVG namespace
  EXPECT_GE(std::count(html.begin(), html.end(), '<') , 100);
  EXPECT_NE(html.find("<polyline"), std::string::npos);
  EXPECT_NE(html.find("no difference resolved"), std::string::npos);
  const auto summary = demo_report_summary(document());
  EXPECT_NE(summary.find("FiberTune: in-distribution success 4/4"), std::string::npos) << summary;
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
