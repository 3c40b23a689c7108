#include "report/svg_chart.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <fmt/format.h>

namespace fibertune::report {
namespace {

constexpr const char* kColors[] = {"#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf"};
constexpr double kLeft = 62, kRight = 16, kTop = 30, kBottom = 44;

std::string num(double v) { return fmt::format("{:.4g}", v); }

std::string px(double v) { return fmt::format("{:.1f}", v); }

// About five round tick values covering [lo, hi].
std::vector<double> ticks(double lo, double hi) {
  const double span = hi - lo;
  const double raw = span / 5;
  const double mag = std::pow(10.0, std::floor(std::log10(raw)));
  double step = mag;
  for (double m : {1.0, 2.0, 5.0, 10.0})
    if (raw <= m * mag) {
      step = m * mag;
      break;
    }
  std::vector<double> out;
  for (double t = std::ceil(lo / step) * step; t <= hi + 1e-9 * span; t += step)
    out.push_back(std::abs(t) < 1e-12 * span ? 0 : t);
  return out;
}

}  // namespace

std::string escape_xml(const std::string& text) {
  std::string out;
  for (char c : text) {
    switch (c) {
      case '&': out += "&amp;"; break;
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '"': out += "&quot;"; break;
      default: out += c;
    }
  }
  return out;
}

std::string svg_line_chart(const Chart& c) {
  double x0 = std::numeric_limits<double>::infinity(), x1 = -x0, y0 = x0, y1 = -x0;
  for (const auto& s : c.series)
    for (const auto& [x, y] : s.points) {
      if (!std::isfinite(x) || !std::isfinite(y)) continue;
      x0 = std::min(x0, x), x1 = std::max(x1, x), y0 = std::min(y0, y), y1 = std::max(y1, y);
    }
  const double w = c.width, h = c.height;
  std::string svg = "<svg xmlns=\"http://www.w3.org/2000/svg\" class=\"chart\" width=\"" + px(w) + "\" height=\"" +
                    px(h) + "\" viewBox=\"0 0 " + px(w) + " " + px(h) + "\">\n";
  svg += "<rect width=\"100%\" height=\"100%\" fill=\"#ffffff\"/>\n";
  svg += "<text x=\"" + px(w / 2) + "\" y=\"18\" text-anchor=\"middle\" font-size=\"14\">" + escape_xml(c.title) +
         "</text>\n";
  if (!std::isfinite(x0)) {
    svg += "<text x=\"" + px(w / 2) + "\" y=\"" + px(h / 2) +
           "\" text-anchor=\"middle\" font-size=\"12\" fill=\"#666\">no data</text>\n</svg>\n";
    return svg;
  }
  if (x1 == x0) x1 = x0 + 1;
  if (y1 == y0) y0 -= 0.5 * (std::abs(y0) + 1e-12), y1 += 0.5 * (std::abs(y1) + 1e-12);
  const double pw = w - kLeft - kRight, ph = h - kTop - kBottom;
  const auto sx = [&](double x) { return kLeft + (x - x0) / (x1 - x0) * pw; };
  const auto sy = [&](double y) { return kTop + (1 - (y - y0) / (y1 - y0)) * ph; };
  svg += "<g font-size=\"11\" fill=\"#333\">\n";
  for (double t : ticks(y0, y1)) {
    svg += "<line x1=\"" + px(kLeft) + "\" x2=\"" + px(kLeft + pw) + "\" y1=\"" + px(sy(t)) + "\" y2=\"" + px(sy(t)) +
           "\" stroke=\"#e5e5e5\"/>";
    svg += "<text x=\"" + px(kLeft - 6) + "\" y=\"" + px(sy(t) + 4) + "\" text-anchor=\"end\">" + num(t) + "</text>\n";
  }
  for (double t : ticks(x0, x1))
    svg +=
        "<text x=\"" + px(sx(t)) + "\" y=\"" + px(kTop + ph + 16) + "\" text-anchor=\"middle\">" + num(t) + "</text>\n";
  svg += "<rect x=\"" + px(kLeft) + "\" y=\"" + px(kTop) + "\" width=\"" + px(pw) + "\" height=\"" + px(ph) +
         "\" fill=\"none\" stroke=\"#999\"/>\n";
  svg += "<text x=\"" + px(kLeft + pw / 2) + "\" y=\"" + px(h - 8) + "\" text-anchor=\"middle\">" +
         escape_xml(c.x_label) + "</text>\n";
  svg += "<text transform=\"translate(14," + px(kTop + ph / 2) + ") rotate(-90)\" text-anchor=\"middle\">" +
         escape_xml(c.y_label) + "</text>\n</g>\n";
  for (size_t i = 0; i < c.series.size(); ++i) {
    const auto color = kColors[i % std::size(kColors)];
    std::string points;
    for (const auto& [x, y] : c.series[i].points)
      if (std::isfinite(x) && std::isfinite(y)) points += px(sx(x)) + "," + px(sy(y)) + " ";
    svg += "<polyline fill=\"none\" stroke=\"" + std::string(color) + "\" stroke-width=\"1.6\" points=\"" + points +
           "\"/>\n";
    const double ly = kTop + 12 + 14.0 * static_cast<double>(i);
    svg += "<line x1=\"" + px(kLeft + pw - 120) + "\" x2=\"" + px(kLeft + pw - 104) + "\" y1=\"" + px(ly) + "\" y2=\"" +
           px(ly) + "\" stroke=\"" + color + "\" stroke-width=\"2\"/>";
    svg += "<text x=\"" + px(kLeft + pw - 100) + "\" y=\"" + px(ly + 4) + "\" font-size=\"11\">" +
           escape_xml(c.series[i].name) + "</text>\n";
  }
  svg += "</svg>\n";
  return svg;
}

}  // namespace fibertune::report
