// `fibertune demo --quick` and `fibertune compare --quick` end to end (about a minute each on 2
// cores): record the target and diagnostic frames, fine-tune the shipped base per arm and seed
// as child processes, evaluate base and arms on paired trials, diagnose, report; a rerun
// resumes; the arms of a seed see identical batches.
#include <gtest/gtest.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "support/jsonl.h"
#include "support/test_support.h"

namespace fibertune {
namespace {

using testing::read_bytes;
using testing::read_jsonl;

namespace fs = std::filesystem;

struct Run {
  int exit_code;
  std::string out;
};

// stderr into the stdout file, as `demo > log 2>&1` would write it.
Run run_cli(const fs::path& dir, const std::string& args) {
  const auto out = dir / "stdout";
  const std::string cmd = std::string(FIBERTUNE_CLI_PATH) + " " + args + " >" + out.string() + " 2>&1";
  const int status = std::system(cmd.c_str());
  return {WEXITSTATUS(status), read_bytes(out)};
}

fs::path fresh_dir(const std::string& name) {
  const auto dir = fs::temp_directory_path() / name;
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

TEST(Demo, FineTunesTheShippedBaseEvaluatesDiagnosesReportsAndResumes) {
  const auto dir = fresh_dir("fibertune_demo_test");
  const auto out = dir / "demo";
  const std::string args = "demo --quick --out " + out.string();

  const auto first = run_cli(dir, args);
  ASSERT_EQ(first.exit_code, 0) << first.out;
  // The built-in config is the documented one.
  EXPECT_EQ(read_bytes(out / "config.toml"),
            read_bytes(fs::path(FIBERTUNE_TEST_DATA_DIR) / ".." / ".." / "configs" / "pi05_mini_pickplace.toml"));
  for (const char* variant : {"baseline", "fibertune"}) {
    const auto run = out / "runs" / variant / "seed_1";
    EXPECT_TRUE(fs::exists(run / "checkpoints" / "last")) << variant;
    const auto config = read_bytes(run / "config.toml");
    EXPECT_NE(config.find(std::string("variant = \"") + variant + "\""), std::string::npos) << config;
    EXPECT_NE(config.find("pi05_mini_sim_base"), std::string::npos) << config;  // fine-tuned from the shipped base
  }
  const auto report = nlohmann::json::parse(read_bytes(out / "report.json"));
  for (const char* arm : {"base", "baseline", "fibertune"}) {
    EXPECT_EQ(report.at("eval").at(arm).at("trials").size(), 4u) << arm;  // 4 colours x 1 trial
    ASSERT_EQ(report.at("diagnostics").at(arm).size(), 1u) << arm;
    EXPECT_TRUE(report.at("diagnostics").at(arm)[0].contains("residual_cka")) << arm;
    EXPECT_TRUE(report.at("diagnostics").at(arm)[0].contains("color_decodability")) << arm;
  }
  EXPECT_EQ(report.at("paired").at("fibertune").at("all").at("success").at("pairs"), 4);
  EXPECT_TRUE(report.at("batch_check").at("equal").get<bool>()) << report.at("batch_check");
  EXPECT_FALSE(report.at("training").at("fibertune").empty());
  const auto md = read_bytes(out / "report.md");
  for (const char* part :
       {"## Protocol", "## Does the setting have the problem", "task success", "FiberTune - Baseline",
        "colour decodability", "residual CKA", "fibertune compare --seeds 8"})
    EXPECT_NE(md.find(part), std::string::npos) << part;
  const auto html = read_bytes(out / "report.html");
  EXPECT_NE(html.find("<svg"), std::string::npos);
  EXPECT_EQ(html.find("<script"), std::string::npos);

  // A rerun reuses every stage and writes the same results; its stage lines reach the log in
  // the order they were written.
  const auto second = run_cli(dir, args);
  ASSERT_EQ(second.exit_code, 0) << second.out;
  const auto reusing = second.out.find("demo: reusing");
  const auto done = second.out.find("demo: done");
  ASSERT_NE(reusing, std::string::npos) << second.out;
  EXPECT_LT(reusing, done) << second.out;
  EXPECT_EQ(second.out.find("demo: fine-tuning"), std::string::npos) << second.out;  // nothing left to train
  const auto again = nlohmann::json::parse(read_bytes(out / "report.json"));
  EXPECT_EQ(again.at("paired"), report.at("paired"));
  EXPECT_EQ(again.at("eval"), report.at("eval"));
  EXPECT_EQ(again.at("timing"), report.at("timing"));  // each stage's time from when it ran
  fs::remove_all(dir);
}

TEST(Compare, ArmsOfASeedSeeIdenticalBatchesAndSeedsPool) {
  const auto dir = fresh_dir("fibertune_compare_test");
  const auto out = dir / "compare";
  const auto run = run_cli(dir,
                           "compare --quick --seeds 2 --episodes 3 --steps 6 --variants baseline,fibertune:2x "
                           "--set train.log_every=1 --out " +
                               out.string());
  ASSERT_EQ(run.exit_code, 0) << run.out;
  const auto report = nlohmann::json::parse(read_bytes(out / "report.json"));
  // The batch-hash check: within a seed every step's chain is equal across arms, across seeds
  // it differs (the data order is part of what a seed varies).
  EXPECT_TRUE(report.at("batch_check").at("equal").get<bool>()) << report.at("batch_check");
  std::vector<std::vector<std::string>> chains;  // [seed][step]
  for (const char* seed : {"seed_1", "seed_2"}) {
    const auto a = read_jsonl(out / "runs" / "baseline" / seed / "metrics.jsonl");
    const auto b = read_jsonl(out / "runs" / "fibertune_2x" / seed / "metrics.jsonl");
    ASSERT_EQ(a.size(), 6u) << seed;  // every step logged
    ASSERT_EQ(a.size(), b.size()) << seed;
    chains.emplace_back();
    for (size_t i = 0; i < a.size(); ++i) {
      EXPECT_EQ(a[i].at("batch_chain"), b[i].at("batch_chain")) << seed << " row " << i;
      chains.back().push_back(a[i].at("batch_chain").get<std::string>());
    }
  }
  EXPECT_NE(chains[0].back(), chains[1].back());
  // The scaled arm ran at twice the config's coefficients.
  const auto lambda_align = [](const fs::path& config) {
    const std::string text = read_bytes(config), key = "\nlambda_align = ";
    const auto at = text.find(key);
    return at == std::string::npos ? -1.0 : std::stod(text.substr(at + key.size()));
  };
  EXPECT_GT(lambda_align(out / "config.toml"), 0.0);
  EXPECT_DOUBLE_EQ(lambda_align(out / "runs" / "fibertune_2x" / "seed_1" / "config.toml"),
                   2 * lambda_align(out / "config.toml"));
  // Pooled over the two seeds' paired trials, with the seeds' own evaluation episodes.
  EXPECT_EQ(report.at("eval").at("baseline").at("trials").size(), 8u);
  EXPECT_EQ(report.at("eval_per_seed").at("base").size(), 2u);
  EXPECT_NE(report.at("eval").at("base").at("trials")[0].at("seed"),
            report.at("eval").at("base").at("trials")[4].at("seed"));
  EXPECT_EQ(report.at("paired").at("fibertune_2x").at("all").at("success").at("pairs"), 8);
  EXPECT_TRUE(report.at("paired").at("fibertune_2x").at("all").at("success").contains("bootstrap95"));
  EXPECT_EQ(report.at("diagnostics").at("fibertune_2x").size(), 2u);
  const auto md = read_bytes(out / "report.md");
  for (const char* part : {"fibertune compare: 2 arms x 2 seeds", "FiberTune 2x - Baseline", "task success per seed"})
    EXPECT_NE(md.find(part), std::string::npos) << part;
  // A bad arm list is one clear line.
  const auto bad = run_cli(dir, "compare --variants fibertune,residual_rank --out " + (dir / "bad").string());
  EXPECT_NE(bad.exit_code, 0);
  EXPECT_NE(bad.out.find("'baseline' must be among the arms"), std::string::npos) << bad.out;
  fs::remove_all(dir);
}

}  // namespace
}  // namespace fibertune
