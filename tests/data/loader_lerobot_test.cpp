// The loader end to end on a real (tiny) LeRobot v3.0 dataset written by LeRobotWriter: an
// episode-level split, the dataset's own statistics, decoded AV1 frames, and the same batches
// for any worker count.
#include <gtest/gtest.h>

#include <algorithm>
#include <numeric>
#include <set>

#include "data/image_transforms.h"
#include "data/lerobot/dataset.h"
#include "data/loader.h"
#include "data/split.h"
#include "lerobot_test_support.h"
#include "support/test_support.h"

namespace fibertune::testing {
namespace {

class LoaderOnLeRobot : public TempDirTest {
 protected:
  void SetUp() override {
    FIBERTUNE_SKIP_WITHOUT_VIDEO();
    TempDirTest::SetUp();
    write_small_dataset(dir_ / "ds", {6, 8, 5, 7});
    dataset_ = LeRobotDataset::open(dir_ / "ds");
  }

  LoaderOptions options() const {
    LoaderOptions o;
    o.batch_size = 4;
    o.seed = 3;
    o.num_workers = 0;
    o.image_size = 32;
    o.action_horizon = 5;
    o.cameras = {{"base_0_rgb", kCamera}, {"left_wrist_0_rgb", ""}};
    o.stats = dataset_->stats();
    return o;
  }

  std::shared_ptr<LeRobotDataset> dataset_;
};

TEST_F(LoaderOnLeRobot, SplitBatchesMatchTheDataset) {
  const auto split = split_episodes(dataset_->episodes(), [] {
    SplitOptions s;
    s.validation_fraction = 0.25;
    s.seed = 1;
    return s;
  }());
  ASSERT_EQ(split.validation.size(), 1u);
  auto o = options();
  o.episodes = split.train;
  o.drop_last = false;
  Loader inline_loader(dataset_, o);
  o.num_workers = 3;
  Loader threaded(dataset_, o);

  const auto& state_stats = dataset_->stats().at("observation.state");
  const auto& action_stats = dataset_->stats().at("action");
  const auto states = dataset_->column("observation.state");  // [N, 6]
  const auto actions = dataset_->column("action");            // [N, 4]
  std::set<int64_t> seen;
  for (int64_t step = 0; step < inline_loader.batches_per_epoch(); ++step) {
    const auto a = *inline_loader.next();
    const auto b = *threaded.next();
    EXPECT_TRUE(torch::equal(a.images, b.images));
    EXPECT_TRUE(torch::equal(a.state, b.state));
    EXPECT_TRUE(torch::equal(a.actions, b.actions));
    EXPECT_TRUE(torch::equal(a.indices, b.indices));
    EXPECT_EQ(a.tasks, b.tasks);
    EXPECT_TRUE(torch::equal(a.image_masks, torch::tensor({true, false}).expand({a.size(), 2})));
    for (int64_t i = 0; i < a.size(); ++i) {
      const int64_t index = a.indices[i].item<int64_t>();
      seen.insert(index);
      const int64_t episode = a.episode_indices[i].item<int64_t>();
      EXPECT_TRUE(std::count(split.train.begin(), split.train.end(), episode)) << episode;
      const auto& range = dataset_->episode(episode);
      EXPECT_EQ(a.tasks[static_cast<size_t>(i)], episode % 2 == 0 ? "pick up the red block" : "open the drawer");
      // The state: QUANTILES with the dataset's q01 / q99, then zero padding to 32.
      const auto want_state = normalize(states[index], state_stats, NormMode::kQuantiles, "observation.state");
      EXPECT_TRUE(torch::allclose(a.state[i].slice(0, 0, 6), want_state, 1e-5, 1e-5));
      EXPECT_TRUE(torch::equal(a.state[i].slice(0, 6), torch::zeros({26})));
      // The chunk: frames index .. index + 4, clamped at the episode end and flagged.
      for (int64_t k = 0; k < 5; ++k) {
        const int64_t q = std::min(index + k, range.to - 1);
        EXPECT_EQ(a.action_is_pad[i][k].item<bool>(), index + k >= range.to);
        const auto want = normalize(actions[q], action_stats, NormMode::kQuantiles, "action");
        EXPECT_TRUE(torch::allclose(a.actions[i][k].slice(0, 0, 4), want, 1e-5, 1e-5));
      }
      // The image: the decoded frame through pi0.5's transform; the empty slot is -1.
      const auto decoded = dataset_->get(index, {}, {kCamera}).cameras.at(kCamera);
      EXPECT_TRUE(torch::equal(a.images[i][0], pi05_image_preprocess(decoded, 32)));
      EXPECT_TRUE(torch::equal(a.images[i][1], -torch::ones({3, 32, 32})));
    }
  }
  EXPECT_EQ(static_cast<int64_t>(seen.size()), inline_loader.frames_per_epoch());
  EXPECT_EQ(inline_loader.frames_per_epoch(), 26 - dataset_->episode(split.validation[0]).length);

  // The validation loader sees exactly the held-out episode, in order.
  auto v = options();
  v.episodes = split.validation;
  v.shuffle = false;
  v.drop_last = false;
  v.epochs = 1;
  Loader validation(dataset_, v);
  std::vector<int64_t> order;
  while (auto batch = validation.next())
    for (int64_t i = 0; i < batch->size(); ++i) order.push_back(batch->indices[i].item<int64_t>());
  const auto& held_out = dataset_->episode(split.validation[0]);
  std::vector<int64_t> expected(static_cast<size_t>(held_out.to - held_out.from));
  std::iota(expected.begin(), expected.end(), held_out.from);
  EXPECT_EQ(order, expected);
}

TEST_F(LoaderOnLeRobot, ResumesMidEpochOnTheDataset) {
  auto o = options();
  o.num_workers = 2;
  Loader uninterrupted(dataset_, o);
  std::vector<Batch> all;
  for (int i = 0; i < 9; ++i) all.push_back(*uninterrupted.next());
  Loader first(dataset_, o);
  for (int i = 0; i < 4; ++i) first.next();
  Loader resumed(dataset_, o, loader_state_from_json(to_json(first.state())));
  for (int i = 4; i < 9; ++i) {
    const auto b = *resumed.next();
    EXPECT_TRUE(torch::equal(b.indices, all[static_cast<size_t>(i)].indices)) << i;
    EXPECT_TRUE(torch::equal(b.images, all[static_cast<size_t>(i)].images)) << i;
    EXPECT_TRUE(torch::equal(b.actions, all[static_cast<size_t>(i)].actions)) << i;
  }
}

TEST_F(LoaderOnLeRobot, MissingStatisticsAreNamed) {
  auto o = options();
  o.stats.erase("action");
  EXPECT_EQ(error_of([&] { Loader(dataset_, o); }),
            "loader: QUANTILES normalisation of 'action' needs its statistics (meta/stats.json), and none were given");
}

}  // namespace
}  // namespace fibertune::testing
