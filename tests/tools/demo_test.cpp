// `fibertune demo --quick` end to end (about a minute and a half on 2 cores): record the target
// and diagnostic frames, fine-tune the shipped base with Baseline and FiberTune as child
// processes, evaluate base and arms on paired trials, diagnose, report; a rerun resumes.
#include <gtest/gtest.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include <nlohmann/json.hpp>

namespace fibertune {
namespace {

std::string slurp(const std::filesystem::path& p) {
  std::ifstream in(p);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

struct Run {
  int exit_code;
  std::string out;
};

// stderr into the stdout file, as `demo > log 2>&1` would write it.
Run run_cli(const std::filesystem::path& dir, const std::string& args) {
  const auto out = dir / "stdout";
  const std::string cmd = std::string(FIBERTUNE_CLI_PATH) + " " + args + " >" + out.string() + " 2>&1";
  const int status = std::system(cmd.c_str());
  return {WEXITSTATUS(status), slurp(out)};
}

TEST(Demo, FineTunesTheShippedBaseEvaluatesDiagnosesReportsAndResumes) {
  const auto dir = std::filesystem::temp_directory_path() / "fibertune_demo_test";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  const auto out = dir / "demo";
  const std::string args = "demo --quick --out " + out.string();

  const auto first = run_cli(dir, args);
  ASSERT_EQ(first.exit_code, 0) << first.out;
  // The built-in config is the documented one.
  EXPECT_EQ(slurp(out / "demo_config.toml"),
            slurp(std::filesystem::path(FIBERTUNE_TEST_DATA_DIR) / ".." / ".." / "configs" / "pi05_mini_pickplace.toml"));
  for (const char* variant : {"baseline", "fibertune"}) {
    EXPECT_TRUE(std::filesystem::exists(out / "runs" / variant / "checkpoints" / "last")) << variant;
    const auto config = slurp(out / "runs" / variant / "config.toml");
    EXPECT_NE(config.find(std::string("variant = \"") + variant + "\""), std::string::npos) << config;
    EXPECT_NE(config.find("pi05_mini_sim_base"), std::string::npos) << config;  // fine-tuned from the shipped base
  }
  const auto report = nlohmann::json::parse(slurp(out / "report.json"));
  for (const char* arm : {"base", "baseline", "fibertune"}) {
    EXPECT_EQ(report.at("eval").at(arm).at("trials").size(), 4u) << arm;  // 4 colours x 1 trial
    EXPECT_TRUE(report.at("diagnostics").at(arm).contains("residual_cka")) << arm;
    EXPECT_TRUE(report.at("diagnostics").at(arm).contains("color_decodability")) << arm;
  }
  EXPECT_EQ(report.at("paired").at("all").at("success").at("pairs"), 4);
  EXPECT_FALSE(report.at("training").at("fibertune").empty());
  const auto md = slurp(out / "report.md");
  for (const char* part : {"## Protocol", "## Does the setting have the problem", "task success", "FiberTune - Baseline",
                           "colour decodability", "residual CKA"})
    EXPECT_NE(md.find(part), std::string::npos) << part;
  const auto html = slurp(out / "report.html");
  EXPECT_NE(html.find("<svg"), std::string::npos);
  EXPECT_EQ(html.find("<script"), std::string::npos);

  // A rerun reuses every stage and writes the same results; its stage lines reach the log in
  // the order they were written.
  const auto second = run_cli(dir, args);
  ASSERT_EQ(second.exit_code, 0) << second.out;
  const auto reusing = second.out.find("demo: reusing");
  const auto training = second.out.find("demo: fine-tuning");
  const auto done = second.out.find("demo: done");
  ASSERT_NE(reusing, std::string::npos) << second.out;
  ASSERT_NE(training, std::string::npos) << second.out;
  EXPECT_LT(reusing, training) << second.out;
  EXPECT_LT(training, done) << second.out;
  const auto again = nlohmann::json::parse(slurp(out / "report.json"));
  EXPECT_EQ(again.at("paired"), report.at("paired"));
  EXPECT_EQ(again.at("eval"), report.at("eval"));
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace fibertune
