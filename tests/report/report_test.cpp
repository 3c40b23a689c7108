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
#include "report_documents.h"

namespace fibertune::report {
namespace {

using nlohmann::json;
using testdoc::document;
using testdoc::three_seeds;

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
  EXPECT_NE(md.find("| colour decodability (linear probe, all hues), chance 0.125 | 0.900 | 0.600 | - |"),
            std::string::npos)
      << md;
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
  EXPECT_NE(md.find("| 3 | 3/4, 0/4 | 3/4, 0/4 | 3/4, 0/4 |"), std::string::npos) << md;
  // Diagnostics paired by seed: differences 0.2, 0.15, 0.1 give 0.15 +- t(2) 4.303 x 0.05 / sqrt(3).
  EXPECT_NE(md.find("FiberTune - Baseline (paired over seeds)"), std::string::npos) << md;
  EXPECT_NE(md.find("+0.15 [0.02578, 0.2742]"), std::string::npos) << md;
  EXPECT_NE(md.find("NOT verified"), std::string::npos) << md;
  EXPECT_EQ(md.find("One seed"), std::string::npos);
}

TEST(ExperimentReport, HtmlIsSelfContainedWithCharts) {
  const auto html = experiment_report_html(document());
  EXPECT_EQ(html.rfind("<!DOCTYPE html>", 0), 0u);
  EXPECT_EQ(html.find("<script"), std::string::npos);
  EXPECT_EQ(html.find("http://www.w3.org/2000/svg"), html.find("http://"));  // the only URL is the SVG namespace
  EXPECT_GE(std::count(html.begin(), html.end(), '<'), 100);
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
