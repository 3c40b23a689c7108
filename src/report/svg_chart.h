// Line charts as inline SVG, for self-contained HTML reports (no scripts, no network).
#pragma once

#include <string>
#include <utility>
#include <vector>

namespace fibertune::report {

struct Series {
  std::string name;
  std::vector<std::pair<double, double>> points;  // (x, y); non-finite y values are skipped
};

struct Chart {
  std::string title;
  std::string x_label = "step";
  std::string y_label;
  std::vector<Series> series;
  int width = 520, height = 300;
};

// The chart as one <svg> element: axes with ticks, a polyline per series in a fixed palette, a
// legend. A chart with no finite point says so in its body instead of drawing empty axes.
std::string svg_line_chart(const Chart& chart);

// Text for SVG / HTML content: &, <, >, " escaped.
std::string escape_xml(const std::string& text);

}  // namespace fibertune::report
