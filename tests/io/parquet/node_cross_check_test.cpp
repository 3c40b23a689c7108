// Files from our writer, read by hyparquet under node: the values it sees must be ours. Skipped
// (with a message saying how to enable it) when node or the npm packages are not installed.
#include <gtest/gtest.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>

#include "io/parquet/writer.h"
#include "parquet_test_support.h"
#include "support/test_support.h"

namespace fibertune::parquet {
namespace {

using nlohmann::json;

const std::filesystem::path kScriptDir = std::filesystem::path(FIBERTUNE_TEST_DATA_DIR) / "parquet";

std::string run(const std::string& command) {
  std::string output;
  FILE* pipe = ::popen(command.c_str(), "r");
  if (pipe == nullptr) return output;
  char buffer[4096];
  size_t n = 0;
  while ((n = std::fread(buffer, 1, sizeof buffer, pipe)) > 0) output.append(buffer, n);
  const int status = ::pclose(pipe);
  return status == 0 ? output : std::string();
}

// The JSON hyparquet should print for rows [0, rows) of the test table.
json expected_rows(int64_t rows) {
  const std::vector<Column> c = parquet::testing::lerobot_columns(0, rows);
  auto list = [&](const Column& column, auto element) {
    return [&column, element](int64_t r) -> json {
      if (column.is_null(r)) return nullptr;
      json out = json::array();
      for (int64_t i = column.offsets[r]; i < column.offsets[r + 1]; ++i) {
        const auto slot = static_cast<size_t>(i);
        const bool present = column.element_validity.empty() || column.element_validity[slot] != 0;
        out.push_back(present ? element(slot) : json(nullptr));
      }
      return out;
    };
  };
  const auto state = list(c[0], [&](size_t i) { return json(static_cast<double>(c[0].get<float>()[i])); });
  const auto action = list(c[1], [&](size_t i) { return json(c[1].get<double>()[i]); });
  const auto ids = list(c[8], [&](size_t i) { return json(std::to_string(c[8].get<int64_t>()[i])); });
  json out = json::array();
  for (int64_t r = 0; r < rows; ++r) {
    const auto i = static_cast<size_t>(r);
    json image = {{"bytes", json::array()}, {"path", c[10].get<std::string>()[i]}};
    for (const char b : c[9].get<std::string>()[i]) image["bytes"].push_back(static_cast<uint8_t>(b));
    out.push_back({
        {"observation.state", state(r)},
        {"action", action(r)},
        {"timestamp", static_cast<double>(c[2].get<float>()[i])},
        {"index", std::to_string(c[3].get<int64_t>()[i])},
        {"episode_index", std::to_string(c[4].get<int64_t>()[i])},
        {"small", c[5].is_null(r) ? json(nullptr) : json(c[5].get<int32_t>()[i])},
        {"flag", c[6].get<uint8_t>()[i] != 0},
        {"task", c[7].is_null(r) ? json(nullptr) : json(c[7].get<std::string>()[i])},
        {"ids", ids(r)},
        {"observation.image", image},
    });
  }
  return out;
}

class NodeCrossCheck : public fibertune::testing::TempDirTest {};

TEST_F(NodeCrossCheck, HyparquetReadsWhatWeWrite) {
  if (run("node --version").empty()) GTEST_SKIP() << "node is not installed; install nodejs to run this check";
  if (!std::filesystem::exists(kScriptDir / "node_modules" / "hyparquet")) {
    GTEST_SKIP() << "hyparquet is not installed; run: cd " << kScriptDir.string()
                 << " && npm install --no-save --no-package-lock parquet-wasm apache-arrow hyparquet hyparquet-writer";
  }
  for (const Codec codec : {Codec::kUncompressed, Codec::kSnappy}) {
    if (!codec_available(codec)) continue;
    SCOPED_TRACE(to_string(codec));
    const auto file = dir_ / ("ours_" + to_string(codec) + ".parquet");
    WriterOptions options;
    options.compression = codec;
    options.rows_per_page = 9;
    const int64_t rows_per_group = 20;
    parquet::testing::write_lerobot(file, options, 2, rows_per_group);
    const std::string output =
        run("node " + (kScriptDir / "read_with_hyparquet.mjs").string() + " " + file.string() + " 2>&1");
    ASSERT_FALSE(output.empty()) << "node read_with_hyparquet.mjs failed on " << file;
    const json actual = json::parse(output);
    const json expected = expected_rows(2 * rows_per_group);
    ASSERT_EQ(actual.size(), expected.size());
    for (size_t r = 0; r < expected.size(); ++r) EXPECT_EQ(actual[r], expected[r]) << "row " << r;
  }
}

}  // namespace
}  // namespace fibertune::parquet
