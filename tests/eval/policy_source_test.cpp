// A LeRobot policy folder (config.json + model.safetensors, statistics given separately;
// train/policy_source.h) runs exactly as the same policy with its processor file: the shipped
// base, rewritten both ways, gives the same actions for the same observation and seed.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <filesystem>
#include <fstream>

#include <nlohmann/json.hpp>

#include "core/assets.h"
#include "core/json_file.h"
#include "data/stats.h"
#include "eval/model_policy.h"
#include "support/test_support.h"
#include "train/policy_source.h"

namespace fibertune {
namespace {

namespace fs = std::filesystem;
using fibertune::testing::error_of;

class PolicySourceTest : public fibertune::testing::TempDirTest {
 protected:
  void SetUp() override {
    TempDirTest::SetUp();
    base_ = asset_path("pi05_mini_sim_base/config.json").parent_path();
    processor_ = read_checkpoint(base_, false).processor;
    // The reference: the base with absolute actions, as a LeRobot folder predicts them.
    reference_ = dir_ / "reference";
    fs::create_directories(reference_);
    for (const char* f : {"config.json", "model.safetensors"}) fs::copy_file(base_ / f, reference_ / f);
    PolicyProcessor absolute = processor_;
    absolute.delta_action_dims.clear();
    write_policy_processor(reference_, absolute);
    // The LeRobot form: features and normalisation in config.json, statistics beside.
    lerobot_ = dir_ / "lerobot";
    fs::create_directories(lerobot_);
    fs::copy_file(base_ / "model.safetensors", lerobot_ / "model.safetensors");
    nlohmann::ordered_json config = nlohmann::ordered_json::parse(read_bounded_file(base_ / "config.json", 1 << 20));
    config["input_features"] = nlohmann::ordered_json::object();
    config["input_features"]["observation.images.wrist"] = {{"type", "VISUAL"}, {"shape", {3, 64, 64}}};
    config["input_features"]["observation.images.front"] = {{"type", "VISUAL"}, {"shape", {3, 64, 64}}};
    config["input_features"]["observation.state"] = {{"type", "STATE"}, {"shape", {6}}};
    config["output_features"] = {{"action", {{"type", "ACTION"}, {"shape", {6}}}}};
    config["normalization_mapping"] = {{"VISUAL", "IDENTITY"}, {"STATE", "QUANTILES"}, {"ACTION", "QUANTILES"}};
    std::ofstream(lerobot_ / "config.json") << config.dump(2);
    stats_ = dir_ / "stats.json";
    write_stats_json(stats_, {{"observation.state", processor_.state_stats}, {"action", processor_.action_stats}});
  }
  fs::path base_, reference_, lerobot_, stats_;
  PolicyProcessor processor_;
};

TEST_F(PolicySourceTest, ReadsTheProcessorFromConfigAndStatistics) {
  const PolicyProcessor p = lerobot_policy_processor(lerobot_, {stats_, {}});
  ASSERT_EQ(p.cameras.size(), 2u);
  EXPECT_EQ(p.cameras[0].key, "observation.images.wrist");  // config.json's order, not sorted
  EXPECT_EQ(p.cameras[1].key, "observation.images.front");
  EXPECT_EQ(p.policy.name, "pi05-mini");
  EXPECT_EQ(p.image_size, 64);
  EXPECT_EQ(p.state_dim, 6);
  EXPECT_EQ(p.action_dim, 6);
  EXPECT_TRUE(p.delta_action_dims.empty());
  EXPECT_TRUE(is_lerobot_policy_folder(lerobot_));
  EXPECT_FALSE(is_lerobot_policy_folder(base_));
}

TEST_F(PolicySourceTest, ActsExactlyAsThePolicyWithItsProcessorFile) {
  // The same camera order as the reference, so the batches are the same.
  auto config = nlohmann::ordered_json::parse(read_bounded_file(lerobot_ / "config.json", 1 << 20));
  auto& in = config["input_features"];
  const auto wrist = in["observation.images.wrist"];
  in.erase("observation.images.wrist");
  in["observation.images.wrist"] = wrist;  // now front, state, wrist: the cameras front, wrist
  std::ofstream(lerobot_ / "config.json") << config.dump(2);

  eval::ModelPolicy lerobot(lerobot_, {"cpu", "", stats_, {}});
  eval::ModelPolicy reference(reference_);
  eval::Observation obs;
  obs.task = "pick up the yellow block and place it in the box";
  obs.state = {10, -20, 30, 40, -5, 60};
  for (const char* camera : {"front", "wrist"}) {
    eval::Image image{96, 96, std::vector<uint8_t>(96 * 96 * 3)};
    for (size_t i = 0; i < image.rgb.size(); ++i) image.rgb[i] = static_cast<uint8_t>(i * 13 + camera[0]);
    obs.images[camera] = image;
  }
  const auto a = lerobot.sample_batch({&obs}, 42), b = reference.sample_batch({&obs}, 42);
  ASSERT_EQ(a.sizes(), b.sizes());
  EXPECT_TRUE(torch::equal(a, b));
}

TEST_F(PolicySourceTest, SaysWhatIsMissing) {
  EXPECT_NE(error_of([&] { read_policy(lerobot_); }).find("--stats DATASET/meta/stats.json"), std::string::npos);
  write_stats_json(stats_, {{"observation.state", processor_.state_stats}});
  EXPECT_NE(error_of([&] {
              read_policy(lerobot_, {stats_, {}});
            }).find("no statistics for 'action'"),
            std::string::npos);
  EXPECT_NE(error_of([&] {
              read_policy(base_, {stats_, {}});
            }).find("--stats is for a LeRobot policy folder"),
            std::string::npos);
  std::ofstream(lerobot_ / "config.json") << R"({"type": "pi05", "fibertune_config": "pi05-mini"})";
  EXPECT_NE(error_of([&] { read_policy(lerobot_, {stats_, {}}); }).find("needs 'input_features'"), std::string::npos);
}

TEST_F(PolicySourceTest, FindsTheWeightsOfEveryForm) {
  EXPECT_EQ(policy_weights_folder(lerobot_), lerobot_);
  EXPECT_EQ(policy_weights_folder(base_), base_);
  EXPECT_NE(error_of([&] { policy_weights_folder(dir_ / "nowhere"); }).find("does not exist"), std::string::npos);
  EXPECT_NE(error_of([&] { policy_weights_folder(dir_); }).find(dir_.string()), std::string::npos);
}

}  // namespace
}  // namespace fibertune
