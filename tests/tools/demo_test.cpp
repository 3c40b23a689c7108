// `fibertune demo` end to end at the smallest size (label slow: about two minutes on 2 cores):
// record, train Baseline and FiberTune, evaluate both on paired trials, report; a rerun resumes.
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
  std::string out, err;
};

// `combined`: stderr into the stdout file, as `demo > log 2>&1` would write it.
Run run_cli(const std::filesystem::path& dir, const std::string& args, bool combined = false) {
  const auto out = dir / "stdout", err = dir / "stderr";
  const std::string cmd = std::string(FIBERTUNE_CLI_PATH) + " --threads 2 " + args + " >" + out.string() +
                          (combined ? " 2>&1" : " 2>" + err.string());
  const int status = std::system(cmd.c_str());
  return {WEXITSTATUS(status), slurp(out), combined ? std::string() : slurp(err)};
}

TEST(Demo, RecordsTrainsEvaluatesAndResumes) {
  const auto dir = std::filesystem::temp_directory_path() / "fibertune_demo_test";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  const auto out = dir / "demo";
  const std::string args = "demo --quick --episodes 3 --steps 4 --trials-per-color 1 --out " + out.string();

  const auto first = run_cli(dir, args);
  ASSERT_EQ(first.exit_code, 0) << first.err;
  // The built-in config is the documented one.
  EXPECT_EQ(slurp(out / "demo_config.toml"),
            slurp(std::filesystem::path(FIBERTUNE_TEST_DATA_DIR) / ".." / ".." / "configs" / "pi05_tiny_pickplace.toml"));
  for (const char* variant : {"baseline", "fibertune"}) {
    EXPECT_TRUE(std::filesystem::exists(out / "runs" / variant / "checkpoints" / "last")) << variant;
    const auto config = slurp(out / "runs" / variant / "config.toml");
    EXPECT_NE(config.find(std::string("variant = \"") + variant + "\""), std::string::npos) << config;
  }
  const auto report = nlohmann::json::parse(slurp(out / "report.json"));
  ASSERT_EQ(report.at("reports").size(), 2u);
  for (const auto& r : report.at("reports")) EXPECT_EQ(r.at("trials").size(), 4u);  // 4 colours x 1 trial
  EXPECT_EQ(report.at("paired").at("success").at("pairs"), 4);
  const auto table = slurp(out / "report.txt");
  EXPECT_NE(table.find("task success"), std::string::npos);
  EXPECT_NE(table.find("FiberTune"), std::string::npos);

  // A rerun reuses the demonstrations, finds both runs complete, and re-evaluates identically.
  // Its stage lines (stdout) and the trainer's log lines (stderr) reach one log file in the
  // order they were written.
  const auto second = run_cli(dir, args, /*combined=*/true);
  ASSERT_EQ(second.exit_code, 0) << second.out;
  const auto reusing = second.out.find("reusing the demonstrations");
  const auto training = second.out.find("demo: training baseline");
  const auto nothing = second.out.find("nothing to do");
  const auto trained = second.out.find("demo: baseline trained");
  ASSERT_NE(reusing, std::string::npos) << second.out;
  ASSERT_NE(nothing, std::string::npos) << second.out;
  EXPECT_LT(reusing, training) << second.out;
  EXPECT_LT(training, nothing) << second.out;
  EXPECT_LT(nothing, trained) << second.out;
  const auto again = nlohmann::json::parse(slurp(out / "report.json"));
  EXPECT_EQ(again.at("paired"), report.at("paired"));
  for (size_t i = 0; i < 2; ++i)
    EXPECT_EQ(again.at("reports")[i].at("trials"), report.at("reports")[i].at("trials"));
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace fibertune
