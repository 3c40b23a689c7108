// The recorder's output read back with LeRobotDataset and checked by the dataset verifier, and
// the CLI's record / verify / eval round trip.
#include <gtest/gtest.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <string>

#include <nlohmann/json.hpp>

#include "data/lerobot/dataset.h"
#include "data/lerobot/verify.h"
#include "sim/recorder.h"
#include "support/test_support.h"

namespace fibertune::sim {
namespace {

using RecordTest = fibertune::testing::TempDirTest;

int run(const std::string& command) {
  const int status = std::system((command + " >/dev/null 2>&1").c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

TEST_F(RecordTest, DatasetReadsBackAndVerifies) {
  RecordOptions o;
  o.episodes = 2;
  o.colors = {"yellow", "purple"};
  o.seed = 7;
  o.out = dir_ / "demo";
  o.env.scene.image_width = o.env.scene.image_height = 64;
  o.steps_after_success = 3;
  o.video.preset = "12";
  const auto summary = record_demonstrations(o);
  EXPECT_EQ(summary.episodes, 2);

  const auto report = verify_lerobot_dataset(o.out);
  for (const auto& p : report.problems) ADD_FAILURE() << p;
  EXPECT_TRUE(report.ok());

  const auto ds = LeRobotDataset::open(o.out);
  EXPECT_EQ(ds->num_episodes(), 2);
  EXPECT_EQ(ds->num_frames(), summary.frames);
  EXPECT_EQ(ds->info().robot_type, "so101_follower");
  EXPECT_DOUBLE_EQ(ds->info().fps, 30);
  const auto cams = ds->camera_keys();
  EXPECT_EQ(cams, (std::vector<std::string>{"observation.images.front", "observation.images.wrist"}));
  const auto first = ds->get(0, {}, cams);
  EXPECT_EQ(first.task, "pick up the yellow block and place it in the box");
  EXPECT_EQ(first.cameras.at("observation.images.front").sizes(), (std::vector<int64_t>{64, 64, 3}));
  const auto second = ds->get(ds->episodes()[1].from, {}, {});
  EXPECT_EQ(second.task, "pick up the purple block and place it in the box");

  // The stored numbers are the episode's: replay episode 0 and compare state and action.
  PickPlaceOptions eo = o.env;
  eo.render = true;
  eo.steps_after_success = o.steps_after_success;
  PickPlaceEnv env(eo);
  ScriptedExpert expert;
  bool success = false;
  const Episode ep = record_episode(env, expert, "yellow", demonstration_seed(7, "yellow", 0), success);
  ASSERT_TRUE(success);
  ASSERT_EQ(ep.length(), ds->episodes()[0].to - ds->episodes()[0].from);
  for (int64_t t : {int64_t{0}, ep.length() / 2, ep.length() - 1}) {
    const auto s = ds->get(t, {}, {});
    EXPECT_TRUE(torch::equal(s.features.at("observation.state").flatten(), ep.features.at("observation.state")[t]))
        << "frame " << t;
    EXPECT_TRUE(torch::equal(s.features.at("action").flatten(), ep.features.at("action")[t]));
  }
}

TEST_F(RecordTest, ActionNoisePerturbsTheArmNotTheLabels) {
  // DART: the executed joints stray (the states differ from a clean run's), the recorded
  // actions are the expert's targets for the states it reached, and the gripper is untouched.
  PickPlaceOptions eo;
  eo.scene.image_width = eo.scene.image_height = 32;
  PickPlaceEnv env(eo);
  ScriptedExpert expert;
  const uint64_t seed = demonstration_seed(7, "yellow", 0);
  bool clean_ok = false, noisy_ok = false;
  const Episode clean = record_episode(env, expert, "yellow", seed, clean_ok);
  const Episode again = record_episode(env, expert, "yellow", seed, clean_ok, 0.0);
  const Episode noisy = record_episode(env, expert, "yellow", seed, noisy_ok, 1.5);
  ASSERT_TRUE(clean_ok);
  EXPECT_TRUE(torch::equal(clean.features.at("observation.state"), again.features.at("observation.state")));
  const auto& cs = clean.features.at("observation.state");
  const auto& ns = noisy.features.at("observation.state");
  const int64_t t = std::min<int64_t>(40, std::min(cs.size(0), ns.size(0)) - 1);
  const double arm_gap = (cs[t].slice(0, 0, 5) - ns[t].slice(0, 0, 5)).abs().max().item<double>();
  EXPECT_GT(arm_gap, 0.05) << "degrees at frame " << t;
  EXPECT_LT(arm_gap, 10.0);
  // The first label is the expert's target before any noise acted.
  EXPECT_TRUE(torch::equal(clean.features.at("action")[0], noisy.features.at("action")[0]));
}

TEST_F(RecordTest, DistractorCountsTakeTurnsForEveryColour) {
  // Episode e has colour e % C and distractor count counts[(e / C) % n]: with two colours and
  // counts {0, 1}, episodes 0-1 have none and 2-3 one; an episode replayed in a scene with the
  // same count gives the same frames.
  RecordOptions o;
  o.episodes = 4;
  o.colors = {"yellow", "purple"};
  o.distractor_counts = {0, 1};
  o.seed = 3;
  o.out = dir_ / "mixture";
  o.env.scene.image_width = o.env.scene.image_height = 64;
  o.steps_after_success = 0;
  o.video.preset = "12";
  const auto summary = record_demonstrations(o);
  ASSERT_EQ(summary.episodes, 4);
  if (summary.failed_attempts > 0) GTEST_SKIP() << "an expert attempt was re-drawn: the seeds below would shift";
  const auto ds = LeRobotDataset::open(o.out);
  const auto recorded = ds->get(ds->episodes()[2].from, {}, {"observation.images.front"})
                            .cameras.at("observation.images.front")
                            .to(torch::kFloat);
  // Episode 2 is yellow's second: its first frame is the scene of that seed with one distractor.
  const auto gap = [&](int distractors) {
    PickPlaceOptions eo = o.env;
    eo.scene.num_distractors = distractors;
    PickPlaceEnv env(eo);
    env.set_condition("yellow");
    auto image = env.reset(demonstration_seed(o.seed, "yellow", 1)).images.at("front");
    const auto rendered = torch::from_blob(image.rgb.data(), {64, 64, 3}, torch::kUInt8).to(torch::kFloat);
    return (recorded - rendered).abs().mean().item<double>();  // video coding is lossy
  };
  EXPECT_LT(gap(1), gap(0));
  o.distractor_counts = {0, 5};
  o.out = dir_ / "bad";
  fibertune::testing::expect_error([&] { record_demonstrations(o); }, {"distractor count 5", "0..4"});
}

TEST_F(RecordTest, CommandLineRecordVerifyAndEval) {
  const std::string cli = FIBERTUNE_CLI_PATH;
  const auto out = (dir_ / "cli_demo").string();
  ASSERT_EQ(run(cli + " sim record --episodes 1 --size 64 --video-preset 12 --out " + out), 0);
  EXPECT_EQ(run(cli + " dataset verify " + out), 0);
  EXPECT_NE(run(cli + " sim record --episodes 1 --out " + out), 0);  // exists: refused

  const auto eval_dir = (dir_ / "eval").string();
  ASSERT_EQ(run(cli +
                " eval --policy expert --env pickplace --colors yellow,green --trials-per-color 1 "
                "--videos 1 --out " +
                eval_dir),
            0);
  std::ifstream in(dir_ / "eval" / "eval.json");
  const auto j = nlohmann::json::parse(in);
  EXPECT_EQ(j["all"]["trials"], 2);
  EXPECT_EQ(j["in_distribution"]["trials"], 1);
  EXPECT_EQ(j["held_out_pooled"]["trials"], 1);
  EXPECT_EQ(j["per_condition"]["green"]["success"]["count"], 1);
  EXPECT_TRUE(std::filesystem::exists(dir_ / "eval" / "videos" / "green_0.mp4"));
  EXPECT_TRUE(j.contains("provenance"));
  // A checkpoint that does not exist is refused (the learned path: tests/eval/model_policy_test).
  EXPECT_NE(run(cli + " eval --checkpoint /nonexistent"), 0);
}

}  // namespace
}  // namespace fibertune::sim
