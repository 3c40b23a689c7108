// meta/info.json of a LeRobot dataset (codebase versions v2.1 and v3.0): the feature schema,
// frame rate, counts and the path templates of data and video files.
// ref: lerobot datasets/utils.py (DEFAULT_FEATURES, INFO_PATH), dataset_metadata.py.
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace fibertune {

enum class LeRobotVersion { kV21, kV30 };

// "float32", "float64", "int64", "int32", "int16", "int8", "uint8", "bool", "string", "image",
// "video" — the dtypes LeRobot declares.
enum class FeatureType { kFloat32, kFloat64, kInt64, kInt32, kInt16, kInt8, kUInt8, kBool, kString, kImage, kVideo };

struct FeatureSpec {
  std::string key;  // e.g. "observation.state"
  FeatureType type = FeatureType::kFloat32;
  std::vector<int64_t> shape;      // [D] for vectors, [H, W, C] for images and videos
  std::vector<std::string> names;  // axis or element names when given (flattened)
  nlohmann::json info;             // the video "info" block (codec, pix_fmt, fps, ...), else null

  bool is_visual() const { return type == FeatureType::kImage || type == FeatureType::kVideo; }
};

struct LeRobotInfo {
  LeRobotVersion version = LeRobotVersion::kV30;
  std::string robot_type;
  double fps = 30;
  int64_t total_episodes = 0;
  int64_t total_frames = 0;
  int64_t total_tasks = 0;
  int64_t chunks_size = 1000;
  double data_files_size_in_mb = 100;   // v3.0
  double video_files_size_in_mb = 200;  // v3.0
  std::string data_path;                // template, e.g. "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
  std::string video_path;               // template; empty when there are no video features
  std::vector<FeatureSpec> features;    // in file order
  nlohmann::json extra;                 // fields this code does not interpret (splits, ...), kept for writing

  const FeatureSpec* find(const std::string& key) const;
  std::vector<const FeatureSpec*> video_features() const;
};

std::string feature_type_name(FeatureType type);

// Reads and validates meta/info.json; every problem is one line naming the file and field.
LeRobotInfo read_lerobot_info(const std::filesystem::path& path);

// Writes info.json atomically (v3.0 layout when info.version is kV30).
void write_lerobot_info(const std::filesystem::path& path, const LeRobotInfo& info);

// Expands a Python str.format template such as "videos/{video_key}/chunk-{chunk_index:03d}" with
// the given integer and string fields. Supports {name} and {name:0Nd}; anything else, or a
// field that is not given, is an error naming the template.
std::string format_path_template(const std::string& pattern, const std::map<std::string, int64_t>& integers,
                                 const std::map<std::string, std::string>& strings = {});

// The default v3.0 feature columns every frame has: timestamp, frame_index, episode_index,
// index, task_index.
std::vector<FeatureSpec> default_frame_features();

}  // namespace fibertune
