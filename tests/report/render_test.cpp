// report.html as a browser draws it: headless Chromium screenshots the report's charts and the
// test checks that each chart with data has drawn its lines where it stands and that a chart
// without data has not. Runs when Debian's `chromium` is installed; skipped, saying so, when not.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

#include "io/png.h"
#include "report/experiment_report.h"
#include "report_documents.h"

namespace fibertune::report {
namespace {

namespace fs = std::filesystem;

// The first of `names` found on PATH, or empty.
fs::path find_on_path(std::initializer_list<const char*> names) {
  const char* path = std::getenv("PATH");
  if (!path) return {};
  const std::string dirs = path;
  for (const char* name : names)
    for (size_t start = 0; start <= dirs.size();) {
      const size_t end = std::min(dirs.find(':', start), dirs.size());
      const fs::path candidate = fs::path(dirs.substr(start, end - start)) / name;
      if (!dirs.substr(start, end - start).empty() && fs::exists(candidate)) return candidate;
      start = end + 1;
    }
  return {};
}

// Pixels of the charts' first series colour (#1f77b4), allowing for anti-aliasing.
int series_pixels(const png::Image& img, int64_t x0, int64_t y0, int64_t w, int64_t h) {
  int n = 0;
  for (int64_t y = y0; y < std::min(y0 + h, img.height); ++y)
    for (int64_t x = x0; x < std::min(x0 + w, img.width); ++x) {
      const uint8_t* p = img.at(x, y);
      n += std::abs(p[0] - 0x1f) < 40 && std::abs(p[1] - 0x77) < 40 && std::abs(p[2] - 0xb4) < 40;
    }
  return n;
}

TEST(ReportRender, ChromiumDrawsTheCharts) {
  const auto chromium = find_on_path({"chromium", "chromium-browser", "google-chrome"});
  if (chromium.empty())
    GTEST_SKIP() << "headless Chromium is not installed (Debian: chromium); report.html's rendering is not checked";
  const auto dir = fs::temp_directory_path() / "fibertune_render_test";
  fs::remove_all(dir);
  fs::create_directories(dir);
  // The report's own chart block, on a page whose layout fixes where each 520 x 300 chart lands:
  // two to a row, 12 px apart.
  const auto html = experiment_report_html(testdoc::document());
  const auto begin = html.find("<div class=\"charts\">");
  const auto end = html.find("</div>", begin);
  ASSERT_NE(begin, std::string::npos);
  ASSERT_NE(end, std::string::npos);
  std::ofstream(dir / "charts.html")
      << "<!DOCTYPE html><html><head><meta charset=\"utf-8\"><style>body{margin:0;width:1064px}"
         ".charts{display:flex;flex-wrap:wrap;gap:12px}</style></head><body>"
      << html.substr(begin, end + 6 - begin) << "</body></html>\n";
  const auto shot = dir / "charts.png";
  const std::string cmd = chromium.string() +
                          " --headless --no-sandbox --disable-gpu --hide-scrollbars --force-device-scale-factor=1"
                          " --window-size=1064,1600 --screenshot=" +
                          shot.string() + " file://" + (dir / "charts.html").string() + " >" +
                          (dir / "chromium.log").string() + " 2>&1";
  ASSERT_EQ(std::system(cmd.c_str()), 0) << "chromium failed; see " << (dir / "chromium.log");
  const auto img = png::read_file(shot);
  ASSERT_EQ(img.width, 1064);
  const auto chart = [&](int k) { return series_pixels(img, (k % 2) * 532, (k / 2) * 312, 520, 300); };
  // The document's curves: task loss (0), rho_aux (2), alignment cosine (3) and removed energy
  // (5) have points; validation loss (1) and the rank loss (4) have none.
  // (A drawn curve across the plot is about 500 such pixels, its legend swatch about 40.)
  for (int k : {0, 2, 3, 5}) EXPECT_GT(chart(k), 200) << "chart " << k << " drew no line";
  for (int k : {1, 4}) EXPECT_LT(chart(k), 5) << "chart " << k << " has no data but drew a line";
  fs::remove_all(dir);
}

}  // namespace
}  // namespace fibertune::report
