// The `fibertune` command line contracts, run as a user would run them.
#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "nn/tensor_file.h"
#include "support/test_support.h"

namespace fibertune {
namespace {

using testing::read_bytes;

struct CliResult {
  int exit_code;
  std::string out, err;
};

class CliTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() /
           ("fibertune_cli_" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
    std::filesystem::create_directories(dir_);
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }

  CliResult run(const std::string& args) {
    const auto out = dir_ / "stdout", err = dir_ / "stderr";
    const std::string cmd =
        std::string(FIBERTUNE_CLI_PATH) + " --threads 1 " + args + " >" + out.string() + " 2>" + err.string();
    const int status = std::system(cmd.c_str());
    return {WEXITSTATUS(status), read_bytes(out), read_bytes(err)};
  }

  // A dump like tests/fixtures/objective/small.safetensors with one tensor replaced or removed.
  std::string edited_dump(const std::string& name, const torch::Tensor& replacement) {
    auto tensors = load_tensors(reference("small"));
    if (replacement.defined())
      tensors[name] = replacement;
    else
      tensors.erase(name);
    std::vector<std::pair<std::string, torch::Tensor>> items(tensors.begin(), tensors.end());
    const auto path = dir_ / "edited.safetensors";
    save_tensors(path, items, {{"eta", "0.0001"}});
    return path.string();
  }

  static std::string reference(const std::string& name) {
    return std::string(FIBERTUNE_TEST_DATA_DIR) + "/objective/" + name + ".safetensors";
  }

  void expect_one_line_error(const CliResult& r, const std::string& needle) {
    EXPECT_NE(r.exit_code, 0);
    EXPECT_NE(r.err.find(needle), std::string::npos) << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  }

  std::filesystem::path dir_;
};

TEST_F(CliTest, ObjectiveEvalWritesEveryReferenceOutput) {
  const auto out = dir_ / "out.safetensors";
  const auto r = run("objective eval --in " + reference("medium") + " --out " + out.string() + " --repeat 2");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto json = nlohmann::json::parse(r.out);
  EXPECT_GT(json.at("median_s").get<double>(), 0.0);
  const auto got = load_tensors(out);
  const auto want = load_tensors(reference("medium"));
  for (const auto& [name, expected] : want) {
    if (!name.starts_with("out.")) continue;
    ASSERT_TRUE(got.count(name)) << name;
    ASSERT_EQ(got.at(name).sizes(), expected.sizes()) << name;
    const double scale = std::max(expected.abs().max().item<double>(), 1e-300);
    EXPECT_LE((got.at(name) - expected).abs().max().item<double>() / scale, 1e-7) << name;
  }
  EXPECT_TRUE(got.count("out.aux_loss"));
}

TEST_F(CliTest, ObjectiveEvalComputesInFloat32ForFloat32Dumps) {
  auto tensors = load_tensors(reference("small"));
  std::vector<std::pair<std::string, torch::Tensor>> items;
  for (const auto& [name, t] : tensors) items.push_back({name, t.to(torch::kFloat)});
  save_tensors(dir_ / "f32.safetensors", items);
  const auto r = run("objective eval --in " + (dir_ / "f32.safetensors").string() + " --out " +
                     (dir_ / "o.safetensors").string() + " --variant residual_rank");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto got = load_tensors(dir_ / "o.safetensors");
  EXPECT_EQ(got.at("out.residual").scalar_type(), torch::kFloat);
  EXPECT_NEAR(got.at("out.rank_loss").item<double>(), tensors.at("out.rank_loss").item<double>(), 1e-4);
  EXPECT_NEAR(got.at("out.aux_loss").item<double>(), 0.00625 * tensors.at("out.rank_loss").item<double>(), 1e-6);
}

TEST_F(CliTest, BadInputGivesOneLineNamingTheTensor) {
  const auto out = (dir_ / "o.safetensors").string();
  expect_one_line_error(run("objective eval --in " + edited_dump("in.teacher", {}) + " --out " + out), "in.teacher");
  expect_one_line_error(
      run("objective eval --in " + edited_dump("in.tokens", torch::randn({2, 5}, torch::kDouble)) + " --out " + out),
      "in.tokens");
  expect_one_line_error(run("objective eval --in " +
                            edited_dump("in.teacher", torch::randn({2, 4, 6}, torch::kDouble)) + " --out " + out),
                        "in.teacher");
  auto nan_tokens = torch::randn({2, 5, 12}, torch::kDouble);
  nan_tokens[0][1][2] = std::nan("");
  expect_one_line_error(run("objective eval --in " + edited_dump("in.tokens", nan_tokens) + " --out " + out),
                        "non-finite");
  expect_one_line_error(
      run("objective eval --in " + edited_dump("in.tokens", torch::ones({2, 5, 12}, torch::kInt)) + " --out " + out),
      "F32 or F64");
  expect_one_line_error(run("objective eval --in " +
                            edited_dump("in.tokens", torch::randn({1, 1, 12}, torch::kDouble)) + " --out " + out),
                        "in.tokens");
  expect_one_line_error(run("objective eval --in " + (dir_ / "missing.safetensors").string() + " --out " + out),
                        "missing.safetensors");
  expect_one_line_error(run("objective eval --in " + reference("small") + " --out " + out + " --variant nope"),
                        "unknown variant");
  EXPECT_FALSE(std::filesystem::exists(out));
}

TEST_F(CliTest, SingleTokenSampleIsRejected) {
  auto tensors = load_tensors(reference("small"));
  tensors["in.tokens"] = tensors["in.tokens"].slice(0, 0, 1).slice(1, 0, 1);
  tensors["in.teacher"] = tensors["in.teacher"].slice(0, 0, 1).slice(1, 0, 1);
  tensors["in.actions"] = tensors["in.actions"].slice(0, 0, 1);
  std::vector<std::pair<std::string, torch::Tensor>> items(tensors.begin(), tensors.end());
  save_tensors(dir_ / "one.safetensors", items);
  expect_one_line_error(
      run("objective eval --in " + (dir_ / "one.safetensors").string() + " --out " + (dir_ / "o.safetensors").string()),
      "B*T");
}

TEST_F(CliTest, DiagnoseJson) {
  torch::manual_seed(0);
  const auto actions = torch::randn({16, 3});
  const auto teacher = torch::randn({16, 4, 5});
  const auto tokens = torch::cat({actions.unsqueeze(1).expand({16, 4, 3}), teacher, torch::randn({16, 4, 2}) * 0.1}, 2);
  save_tensors(dir_ / "f.safetensors", {{"in.tokens", tokens}, {"in.teacher", teacher}, {"in.actions", actions}});
  const auto r = run("diagnose --features " + (dir_ / "f.safetensors").string() + " --json");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  for (const char* key : {"residual_cka", "residual_effective_rank", "full_token_cka", "full_token_effective_rank",
                          "h_shape", "probe_r2"})
    EXPECT_TRUE(j.contains(key)) << key;
  EXPECT_GT(j["residual_cka"].get<double>(), j["full_token_cka"].get<double>());
  EXPECT_EQ(j["settings"]["probe_ridge_scale"], "relative");

  // The diagnostic probe's ridge is the user's to set; a strong one leaves more action in the
  // residual.
  const auto strong = run("diagnose --features " + (dir_ / "f.safetensors").string() +
                          " --json --probe-ridge 1e3 --probe-ridge-scale absolute");
  ASSERT_EQ(strong.exit_code, 0) << strong.err;
  const auto js = nlohmann::json::parse(strong.out);
  EXPECT_EQ(js["settings"]["probe_ridge"], 1e3);
  EXPECT_LT(js["probe_r2"].get<double>(), j["probe_r2"].get<double>());
  expect_one_line_error(run("diagnose --features " + (dir_ / "f.safetensors").string() + " --probe-ridge-scale log"),
                        "--probe-ridge-scale");
  save_tensors(dir_ / "bad.safetensors", {{"in.tokens", tokens}, {"in.teacher", teacher}});
  expect_one_line_error(run("diagnose --features " + (dir_ / "bad.safetensors").string()), "in.actions");
}

TEST_F(CliTest, HelpForEverySubcommandAndPlannedOnesFailCleanly) {
  for (const char* sub :
       {"objective",    "objective eval", "objective bench", "diagnose",        "train",         "eval",
        "demo",         "serve",          "serve bench",     "export",          "dataset",       "dataset bench",
        "dataset info", "dataset get",    "dataset verify",  "dataset convert", "dataset stats", "sim",
        "sim record",   "sim bench",      "report",          "model",           "model inspect", "model bench"}) {
    const auto r = run(std::string(sub) + " --help");
    EXPECT_EQ(r.exit_code, 0) << sub << ": " << r.err;
    EXPECT_NE(r.out.find("Usage"), std::string::npos) << sub;
  }
  // Without --checkpoint; or, in a build without Boost.Beast / msgpack-cxx, not available.
  expect_one_line_error(run("serve"), "serve");
  expect_one_line_error(run("report"), "not available");
  expect_one_line_error(run("demo --episodes 2 --out " + (dir_ / "demo").string()), "--episodes must be >= 3");
  expect_one_line_error(run("dataset info some/dir"), "some/dir");
  expect_one_line_error(run("no-such-command"), "no-such-command");
  expect_one_line_error(run("objective eval --in"), "--in");
}

TEST_F(CliTest, DatasetBenchRunsEndToEnd) {
  const auto json = dir_ / "bench.json";
  const auto r = run("dataset bench --cameras 1 --frames 8 --size 64 --json " + json.string());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("frames/s"), std::string::npos) << r.out;
  const std::string text = read_bytes(json);
  EXPECT_NE(text.find("\"fibertune_fps\""), std::string::npos) << text;
}

}  // namespace
}  // namespace fibertune
