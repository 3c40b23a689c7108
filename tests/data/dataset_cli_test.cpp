// `fibertune dataset info / get / verify / stats`, run as a user runs them.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cstdlib>
#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "data/stats.h"
#include "io/parquet/reader.h"
#include "io/parquet/writer.h"
#include "lerobot_test_support.h"
#include "support/test_support.h"

namespace fibertune::testing {
namespace {

namespace fs = std::filesystem;
using Json = nlohmann::json;

struct CliResult {
  int exit_code;
  std::string out, err;
};

class DatasetCli : public TempDirTest {
 protected:
  void SetUp() override {
    FIBERTUNE_SKIP_WITHOUT_VIDEO();
    TempDirTest::SetUp();
    root_ = dir_ / "ds";
    write_small_dataset(root_, {6, 8, 5});
  }

  CliResult run(const std::string& args) {
    const auto out = dir_ / "stdout", err = dir_ / "stderr";
    const std::string cmd =
        std::string(FIBERTUNE_CLI_PATH) + " --threads 1 " + args + " >" + out.string() + " 2>" + err.string();
    const int status = std::system(cmd.c_str());
    return {WEXITSTATUS(status), read_bytes(out), read_bytes(err)};
  }

  void expect_one_line_error(const CliResult& r, const std::string& needle) {
    EXPECT_NE(r.exit_code, 0);
    EXPECT_NE(r.err.find(needle), std::string::npos) << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  }

  // Rewrites data file `rel` of the dataset with `edit` applied to column `name`.
  void edit_column(const std::string& rel, const std::string& name, const std::function<void(parquet::Column&)>& edit) {
    const auto path = root_ / rel;
    const auto reader = parquet::Reader::open(path);
    parquet::SchemaBuilder schema;
    std::vector<parquet::Column> columns;
    for (const auto& d : reader.schema()) {
      const auto type =
          d.type == parquet::PhysicalType::kFloat ? parquet::ValueType::kFloat : parquet::ValueType::kInt64;
      if (d.is_list())
        schema.list(d.path, type);
      else
        schema.column(d.path, type);
      columns.push_back(reader.read_column(d.path));
      if (d.path == name) edit(columns.back());
    }
    parquet::Writer writer(path, schema);
    writer.write_row_group(columns);
    writer.close();
  }

  fs::path root_;
};

TEST_F(DatasetCli, InfoSummarisesTheDataset) {
  const auto r = run("dataset info " + root_.string());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  for (const std::string needle : {"codebase_version: v3.0", "fps: 30", "episodes: 3", "frames: 19", "tasks: 2",
                                   "0: pick up the red block", "1: open the drawer"})
    EXPECT_NE(r.out.find(needle), std::string::npos) << needle << " in\n" << r.out;
  // Each feature on a line with its dtype and shape.
  std::istringstream lines(r.out);
  std::map<std::string, std::string> features;
  for (std::string line; std::getline(lines, line);) {
    std::istringstream words(line);
    std::string key, dtype;
    if (line.starts_with("  ") && line.find('[') != std::string::npos && words >> key >> dtype)
      features[key] = dtype + line.substr(line.find('['));
  }
  EXPECT_EQ(features["observation.state"].substr(0, 10), "float32[6]");
  EXPECT_EQ(features[kCamera].substr(0, 17), "video[64, 64, 3] ");
  EXPECT_EQ(features["index"], "int64[1]");
  const auto j = run("dataset info --json " + root_.string());
  ASSERT_EQ(j.exit_code, 0) << j.err;
  const auto info = Json::parse(j.out);
  EXPECT_EQ(info["frames"], 19);
  EXPECT_EQ(info["features"]["action"]["shape"], Json{4});
}

TEST_F(DatasetCli, GetPrintsExactlyOneJsonObject) {
  const auto r = run("dataset get " + root_.string() + " 9 --json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(std::count(r.out.begin(), r.out.end(), '\n'), 1) << r.out;
  const auto j = Json::parse(r.out);
  EXPECT_EQ(j["index"], 9);
  EXPECT_EQ(j["episode_index"], 1);
  EXPECT_EQ(j["frame_index"], 3);
  EXPECT_NEAR(j["timestamp"].get<double>(), 0.1, 1e-6);
  EXPECT_EQ(j["task"], "open the drawer");
  const auto want = synthetic_episode(1, 8, "open the drawer");
  const auto state = want.features.at("observation.state")[3];
  ASSERT_EQ(j["observation.state"].size(), 6u);
  for (int64_t i = 0; i < 6; ++i) EXPECT_EQ(j["observation.state"][i].get<double>(), state[i].item<float>());
  EXPECT_EQ(j["action"].size(), 4u);
  EXPECT_EQ(j[kCamera]["shape"], (Json{kHeight, kWidth, 3}));
  const auto mean = want.cameras.at(kCamera)[3].to(torch::kDouble).mean(std::vector<int64_t>{0, 1});
  for (int64_t c = 0; c < 3; ++c) EXPECT_NEAR(j[kCamera]["mean"][c].get<double>(), mean[c].item<double>(), 2.0);
}

TEST_F(DatasetCli, BadArgumentsAreOneLineErrors) {
  expect_one_line_error(run("dataset get " + root_.string() + " 19 --json"), "frame 19 is out of range (19 frames)");
  expect_one_line_error(run("dataset info " + (dir_ / "nowhere").string()), "not a directory");
  expect_one_line_error(run("dataset stats " + (dir_ / "nowhere").string()), "not a directory");
}

TEST_F(DatasetCli, VerifyPassesAGoodDataset) {
  const auto r = run("dataset verify " + root_.string());
  EXPECT_EQ(r.exit_code, 0) << r.out << r.err;
  EXPECT_NE(r.out.find("ok: "), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("3 episodes, 19 frames, 1 data files, 1 video files, 19 video frames decoded"),
            std::string::npos)
      << r.out;
}

TEST_F(DatasetCli, VerifyCatchesACorruptedIndex) {
  edit_column("data/chunk-000/file-000.parquet", "index",
              [](parquet::Column& c) { std::get<std::vector<int64_t>>(c.values)[10] = 12; });
  const auto r = run("dataset verify " + root_.string());
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.out.find("problem: "), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("data/chunk-000/file-000.parquet: row 12: index 12 is repeated (first at row 10)"),
            std::string::npos)
      << r.out;
  EXPECT_NE(r.err.find("verify found 1 problem"), std::string::npos) << r.err;
}

TEST_F(DatasetCli, VerifyCatchesAMissingVideo) {
  fs::remove(root_ / "videos" / kCamera / "chunk-000/file-000.mp4");
  const auto r = run("dataset verify " + root_.string());
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.out.find("video file videos/" + kCamera + "/chunk-000/file-000.mp4 is missing"), std::string::npos)
      << r.out;
}

TEST_F(DatasetCli, VerifyListsEveryProblemItFinds) {
  // Timestamps off the frame grid in episode 2, and a stats file without one feature.
  edit_column("data/chunk-000/file-000.parquet", "timestamp",
              [](parquet::Column& c) { std::get<std::vector<float>>(c.values)[15] += 0.01f; });
  auto stats = read_stats_json(root_ / "meta/stats.json");
  stats.erase("action");
  write_stats_json(root_ / "meta/stats.json", stats);
  const auto r = run("dataset verify " + root_.string());
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.out.find("data/chunk-000/file-000.parquet: episode 2 frame 1 (index 15): timestamp"), std::string::npos)
      << r.out;
  EXPECT_NE(r.out.find("meta/stats.json has no statistics for 'action'"), std::string::npos) << r.out;
  EXPECT_NE(r.err.find("verify found"), std::string::npos) << r.err;
}

TEST_F(DatasetCli, StatsRecomputesWhatTheWriterWrote) {
  const auto written = read_stats_json(root_ / "meta/stats.json");
  fs::remove(root_ / "meta/stats.json");
  const auto missing = run("dataset verify " + root_.string());
  EXPECT_NE(missing.exit_code, 0);
  EXPECT_NE(missing.out.find("meta/stats.json is missing"), std::string::npos) << missing.out;
  const auto r = run("dataset stats " + root_.string());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("wrote "), std::string::npos);
  const auto recomputed = read_stats_json(root_ / "meta/stats.json");
  ASSERT_EQ(recomputed.size(), written.size());
  for (const auto& [key, s] : written) {
    ASSERT_TRUE(recomputed.count(key)) << key;
    for (const auto& name : stat_names()) {
      const auto& a = stat_by_name(s, name);
      const auto& b = stat_by_name(recomputed.at(key), name);
      ASSERT_TRUE(b.defined()) << key << " " << name;
      // Numbers are exact; camera statistics come from decoded frames (AV1 at CRF 30).
      // Extremes of decoded pixels move most (ringing near edges), the mean least.
      const bool extreme = name == "min" || name == "max" || name == "q01" || name == "q99";
      const double tolerance = key != kCamera ? 1e-9 : extreme ? 0.1 : 0.02;
      EXPECT_TRUE(torch::allclose(a, b, 0, tolerance)) << key << " " << name << "\n" << a << "\n" << b;
    }
  }
  EXPECT_EQ(run("dataset verify " + root_.string()).exit_code, 0);
}

}  // namespace
}  // namespace fibertune::testing
