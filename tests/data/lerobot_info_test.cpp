// meta/info.json: the schema of LeRobot v2.1 and v3.0 datasets, and their path templates.
#include <gtest/gtest.h>

#include <fstream>

#include "core/error.h"
#include "data/lerobot/info.h"
#include "support/test_support.h"

namespace fibertune {
namespace {

// Shaped like the info.json of a LeRobot v3.0 SO-101 recording.
const char* const kV30Info = R"({
  "codebase_version": "v3.0",
  "robot_type": "so101_follower",
  "total_episodes": 90,
  "total_frames": 27000,
  "total_tasks": 3,
  "chunks_size": 1000,
  "data_files_size_in_mb": 100,
  "video_files_size_in_mb": 200,
  "fps": 30,
  "splits": {"train": "0:90"},
  "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
  "video_path": "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4",
  "features": {
    "action": {"dtype": "float32", "shape": [6],
               "names": ["shoulder_pan.pos", "shoulder_lift.pos", "elbow_flex.pos",
                         "wrist_flex.pos", "wrist_roll.pos", "gripper.pos"]},
    "observation.state": {"dtype": "float32", "shape": [6], "names": null},
    "observation.images.front": {"dtype": "video", "shape": [128, 128, 3],
      "names": ["height", "width", "channels"],
      "info": {"video.height": 128, "video.width": 128, "video.codec": "av1",
               "video.pix_fmt": "yuv420p", "video.fps": 30, "video.channels": 3, "has_audio": false}},
    "timestamp": {"dtype": "float32", "shape": [1], "names": null},
    "frame_index": {"dtype": "int64", "shape": [1], "names": null},
    "episode_index": {"dtype": "int64", "shape": [1], "names": null},
    "index": {"dtype": "int64", "shape": [1], "names": null},
    "task_index": {"dtype": "int64", "shape": [1], "names": null}
  }
})";

class LeRobotInfoTest : public testing::TempDirTest {
 protected:
  std::filesystem::path write(const std::string& text) {
    const auto path = dir_ / "info.json";
    std::ofstream(path) << text;
    return path;
  }
  void expect_error(const std::string& text, const std::string& needle) {
    try {
      read_lerobot_info(write(text));
      ADD_FAILURE() << "no error; expected one mentioning " << needle;
    } catch (const Error& e) {
      const std::string message = e.what();
      EXPECT_NE(message.find("info.json"), std::string::npos) << message;
      EXPECT_NE(message.find(needle), std::string::npos) << message;
    }
  }
  static std::string replaced(std::string text, const std::string& from, const std::string& to) {
    text.replace(text.find(from), from.size(), to);
    return text;
  }
};

TEST_F(LeRobotInfoTest, ReadsAVersion3Schema) {
  const auto info = read_lerobot_info(write(kV30Info));
  EXPECT_EQ(info.version, LeRobotVersion::kV30);
  EXPECT_EQ(info.robot_type, "so101_follower");
  EXPECT_EQ(info.fps, 30);
  EXPECT_EQ(info.total_episodes, 90);
  EXPECT_EQ(info.total_frames, 27000);
  ASSERT_EQ(info.features.size(), 8u);
  EXPECT_EQ(info.features[0].key, "action");  // file order is kept
  EXPECT_EQ(info.features[0].names.size(), 6u);
  const auto* front = info.find("observation.images.front");
  ASSERT_NE(front, nullptr);
  EXPECT_EQ(front->type, FeatureType::kVideo);
  EXPECT_EQ(front->shape, (std::vector<int64_t>{128, 128, 3}));
  EXPECT_EQ(front->info["video.codec"], "av1");
  EXPECT_EQ(info.video_features().size(), 1u);
  EXPECT_EQ(info.extra["splits"]["train"], "0:90");
}

TEST_F(LeRobotInfoTest, WritesWhatItReads) {
  const auto info = read_lerobot_info(write(kV30Info));
  const auto path = dir_ / "copy.json";
  write_lerobot_info(path, info);
  const auto back = read_lerobot_info(path);
  EXPECT_EQ(back.features.size(), info.features.size());
  for (size_t i = 0; i < info.features.size(); ++i) {
    EXPECT_EQ(back.features[i].key, info.features[i].key);
    EXPECT_EQ(back.features[i].type, info.features[i].type);
    EXPECT_EQ(back.features[i].shape, info.features[i].shape);
    EXPECT_EQ(back.features[i].names, info.features[i].names);
    EXPECT_EQ(back.features[i].info, info.features[i].info);
  }
  EXPECT_EQ(back.data_path, info.data_path);
  EXPECT_EQ(back.extra, info.extra);
}

TEST_F(LeRobotInfoTest, ReadsVersion21) {
  std::string text = replaced(kV30Info, "\"v3.0\"", "\"v2.1\"");
  text = replaced(text, "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
                  "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet");
  const auto info = read_lerobot_info(write(text));
  EXPECT_EQ(info.version, LeRobotVersion::kV21);
  EXPECT_EQ(format_path_template(info.data_path, {{"episode_chunk", 0}, {"episode_index", 42}}),
            "data/chunk-000/episode_000042.parquet");
}

TEST_F(LeRobotInfoTest, BadFieldsGetOneLineNamingThem) {
  expect_error(replaced(kV30Info, "\"v3.0\"", "\"v1.6\""), "codebase_version 'v1.6'");
  expect_error(replaced(kV30Info, "\"fps\": 30", "\"fps\": \"30\""), "info.json.fps: expected a number, got \"30\"");
  expect_error(replaced(kV30Info, "\"fps\": 30", "\"fps\": 0"), "info.json.fps: expected a positive number, got 0");
  expect_error(replaced(kV30Info, "\"total_frames\": 27000,", ""), "info.json: missing field 'total_frames'");
  expect_error(replaced(kV30Info, "\"total_frames\": 27000,", "\"total_frames\": -1,"),
               "info.json.total_frames: expected a non-negative integer, got -1");
  expect_error(replaced(kV30Info, "\"chunks_size\": 1000,", "\"chunks_size\": 0,"),
               "info.json.chunks_size: expected a positive integer");
  expect_error(
      replaced(kV30Info, "\"dtype\": \"float32\", \"shape\": [6],\n", "\"dtype\": \"float16\", \"shape\": [6],\n"),
      "'action'");
  expect_error(replaced(kV30Info, "\"shape\": [128, 128, 3]", "\"shape\": [128, 128]"), "[H, W, C]");
  expect_error(
      replaced(kV30Info, "\"video_path\": \"videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4\",",
               ""),
      "video_path");
  expect_error("{\"codebase_version\": ", "not valid JSON");
}

TEST(PathTemplate, ExpandsPythonFormatFields) {
  EXPECT_EQ(format_path_template("videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4",
                                 {{"chunk_index", 2}, {"file_index", 17}}, {{"video_key", "observation.images.front"}}),
            "videos/observation.images.front/chunk-002/file-017.mp4");
  EXPECT_EQ(format_path_template("a-{n}", {{"n", 12345}}), "a-12345");
  EXPECT_EQ(format_path_template("{n:03d}", {{"n", 12345}}), "12345");  // wider than the width
  EXPECT_THROW(format_path_template("{missing}", {}), Error);
  EXPECT_THROW(format_path_template("{n:x}", {{"n", 1}}), Error);
  EXPECT_THROW(format_path_template("{n", {{"n", 1}}), Error);
  EXPECT_THROW(format_path_template("{n}", {{"n", -1}}), Error);
}

}  // namespace
}  // namespace fibertune
