// Reading LeRobot v2.1 (one parquet and one mp4 per episode, jsonl metadata) from a fixture
// written by independent writers: tests/fixtures/lerobot/make_v21_fixture.{py,mjs} (PyAV with
// libsvtav1, arrow-rs). The formulas below are those of the scripts.
#include <gtest/gtest.h>

#include "data/lerobot/dataset.h"
#include "data/lerobot/verify.h"
#include "lerobot_test_support.h"
#include "support/test_support.h"

namespace fibertune::testing {
namespace {

namespace fs = std::filesystem;

const fs::path kFixture = fs::path(FIBERTUNE_TEST_DATA_DIR) / "lerobot" / "v21";
const std::string kTop = "observation.images.top";
const int64_t kLengths[] = {12, 9};

torch::Tensor picture(int64_t ep, int64_t i) {
  auto y = torch::arange(64, torch::kLong).view({64, 1}).expand({64, 64});
  auto x = torch::arange(64, torch::kLong).view({1, 64}).expand({64, 64});
  auto img = torch::stack({4 * x + 20 * ep, 4 * y, torch::full({64, 64}, 40 + 12 * i, torch::kLong)}, -1);
  return img.clamp(0, 255).to(torch::kByte);
}

torch::Tensor state(int64_t ep, int64_t i) {
  return torch::tensor({ep * 10 + i * 0.5, ep * 10 + i * 0.5 + 1, ep * 10 + i * 0.5 + 2}, torch::kFloat);
}

torch::Tensor action(int64_t ep, int64_t i) {
  return torch::tensor({-i * 0.25, -i * 0.25 - 1, -i * 0.25 - 2}, torch::kFloat);
}

class LeRobotV21 : public ::testing::Test {
 protected:
  void SetUp() override { FIBERTUNE_SKIP_WITHOUT_VIDEO(); }
};

TEST_F(LeRobotV21, ReadsTheIndependentFixture) {
  const auto ds = LeRobotDataset::open(kFixture);
  EXPECT_EQ(ds->info().version, LeRobotVersion::kV21);
  EXPECT_EQ(ds->info().fps, 10);
  ASSERT_EQ(ds->num_episodes(), 2);
  EXPECT_EQ(ds->num_frames(), 21);
  EXPECT_EQ(ds->tasks(), (std::vector<std::string>{"stack the blocks", "push the button"}));
  EXPECT_EQ(ds->camera_keys(), std::vector<std::string>{kTop});
  EXPECT_EQ(ds->episode(1).from, 12);
  EXPECT_EQ(ds->episode(1).to, 21);
  EXPECT_EQ(ds->episode(1).data_file, kFixture / "data/chunk-000/episode_000001.parquet");
  EXPECT_EQ(ds->episode(1).videos.at(kTop).file,
            kFixture / "videos/chunk-000/observation.images.top/episode_000001.mp4");
  EXPECT_EQ(ds->episode(1).videos.at(kTop).from_timestamp, 0.0) << "one video per episode";
  int64_t g = 0;
  for (int64_t ep = 0; ep < 2; ++ep)
    for (int64_t i = 0; i < kLengths[ep]; ++i, ++g) {
      const auto s = ds->get(g, {}, {kTop});
      EXPECT_EQ(s.episode_index, ep);
      EXPECT_EQ(s.frame_index, i);
      EXPECT_EQ(s.timestamp, static_cast<double>(static_cast<float>(i / 10.0)));
      EXPECT_EQ(s.task, ep == 0 ? "stack the blocks" : "push the button");
      EXPECT_TRUE(torch::equal(s.features.at("observation.state"), state(ep, i))) << g;
      EXPECT_TRUE(torch::equal(s.features.at("action"), action(ep, i))) << g;
      const auto& frame = s.cameras.at(kTop);
      const double right = psnr(frame, picture(ep, i));
      EXPECT_GE(right, 35.0) << "episode " << ep << " frame " << i;
      if (i + 1 < kLengths[ep]) {
        EXPECT_GT(right, psnr(frame, picture(ep, i + 1))) << "episode " << ep << " frame " << i;
      }
    }
}

TEST_F(LeRobotV21, DeltaQueriesStayInsideTheEpisode) {
  const auto ds = LeRobotDataset::open(kFixture);
  const auto s = ds->get(10, {{"action", {-1, 0, 1, 2, 3}}}, {});
  EXPECT_TRUE(torch::equal(s.is_pad.at("action_is_pad"), torch::tensor({0, 0, 0, 1, 1}).to(torch::kBool)));
  EXPECT_TRUE(torch::equal(s.features.at("action")[4], action(0, 11))) << "clamped to episode 0's last frame";
}

TEST_F(LeRobotV21, AggregatesEpisodesStatsWithoutAStatsFile) {
  const auto ds = LeRobotDataset::open(kFixture);
  ASSERT_FALSE(fs::exists(kFixture / "meta/stats.json"));
  const auto& s = ds->stats().at("observation.state");
  std::vector<torch::Tensor> rows;
  for (int64_t ep = 0; ep < 2; ++ep)
    for (int64_t i = 0; i < kLengths[ep]; ++i) rows.push_back(state(ep, i).to(torch::kDouble));
  const auto all = torch::stack(rows);
  EXPECT_TRUE(torch::allclose(s.mean, all.mean(0), 0, 1e-9));
  EXPECT_TRUE(torch::allclose(s.std, all.std(0, false), 0, 1e-9));
  EXPECT_EQ(s.count.item<double>(), 21);
  EXPECT_EQ(ds->stats().at(kTop).mean.sizes(), (std::vector<int64_t>{3, 1, 1}));
}

TEST_F(LeRobotV21, VerifyAndReadEpisode) {
  const auto report = verify_lerobot_dataset(kFixture);
  EXPECT_TRUE(report.ok()) << (report.problems.empty() ? "" : report.problems.front());
  EXPECT_EQ(report.video_files, 2);
  EXPECT_EQ(report.video_frames_decoded, 21);
  const auto ds = LeRobotDataset::open(kFixture);
  const auto e = ds->read_episode(1);
  EXPECT_EQ(e.task, "push the button");
  EXPECT_EQ(e.cameras.at(kTop).size(0), 9);
  EXPECT_TRUE(torch::equal(e.features.at("action")[8], action(1, 8)));
}

class LeRobotV21BadInput : public TempDirTest {
 protected:
  void SetUp() override {
    FIBERTUNE_SKIP_WITHOUT_VIDEO();
    TempDirTest::SetUp();
    root_ = dir_ / "v21";
    fs::copy(kFixture, root_, fs::copy_options::recursive);
  }
  std::string open_error() const {
    return error_of([&] { LeRobotDataset::open(root_); });
  }
  fs::path root_;
};

TEST_F(LeRobotV21BadInput, CorruptJsonLinesNameFileAndLine) {
  auto text = read_bytes(root_ / "meta/episodes.jsonl");
  text.insert(text.find('\n') + 1, "{\"episode_index\": 7, \"tasks\": [\n");
  write_bytes(root_ / "meta/episodes.jsonl", text);
  EXPECT_NE(open_error().find("meta/episodes.jsonl: line 2: not valid JSON"), std::string::npos) << open_error();
  fs::copy_file(kFixture / "meta/episodes.jsonl", root_ / "meta/episodes.jsonl", fs::copy_options::overwrite_existing);
  write_bytes(root_ / "meta/tasks.jsonl",
              "{\"task_index\": 0, \"task\": \"a\"}\n{\"task_index\": 0, \"task\": \"b\"}\n");
  EXPECT_NE(open_error().find("meta/tasks.jsonl: entry 1: task_index 0 is out of range or repeated"), std::string::npos)
      << open_error();
  fs::remove(root_ / "meta/tasks.jsonl");
  EXPECT_NE(open_error().find("meta/tasks.jsonl: cannot open"), std::string::npos) << open_error();
}

TEST_F(LeRobotV21BadInput, MissingEpisodeFiles) {
  fs::remove(root_ / "data/chunk-000/episode_000001.parquet");
  EXPECT_NE(open_error().find("data file data/chunk-000/episode_000001.parquet is missing"), std::string::npos)
      << open_error();
  fs::copy_file(kFixture / "data/chunk-000/episode_000001.parquet", root_ / "data/chunk-000/episode_000001.parquet");
  fs::remove(root_ / "videos/chunk-000/observation.images.top/episode_000000.mp4");
  EXPECT_NE(open_error().find("video file videos/chunk-000/observation.images.top/episode_000000.mp4 is missing"),
            std::string::npos)
      << open_error();
}

TEST_F(LeRobotV21BadInput, EpisodesJsonlLongerThanTheData) {
  // Episode 1 claims 12 frames where its file holds 9: the table points outside the data.
  write_bytes(root_ / "meta/episodes.jsonl",
              "{\"episode_index\": 0, \"tasks\": [\"stack the blocks\"], \"length\": 12}\n"
              "{\"episode_index\": 1, \"tasks\": [\"push the button\"], \"length\": 12}\n");
  EXPECT_NE(
      open_error().find("episode 1: dataset_from_index 12 / dataset_to_index 24 point outside the data (21 frames)"),
      std::string::npos)
      << open_error();
}

}  // namespace
}  // namespace fibertune::testing
