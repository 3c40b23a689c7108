// Whole-dataset checks and statistics for `fibertune dataset verify` and `dataset stats`.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "data/lerobot/dataset.h"
#include "data/stats.h"

namespace fibertune {

struct VerifyReport {
  // One self-contained line per problem, naming the file and the row, episode or timestamp.
  std::vector<std::string> problems;
  int64_t episodes = 0;
  int64_t frames = 0;
  int64_t data_files = 0;
  int64_t video_files = 0;
  int64_t video_frames_decoded = 0;
  int64_t image_frames_decoded = 0;  // PNG frames of `image` features
  bool ok() const { return problems.empty(); }
};

// Checks every file, index and timestamp of the dataset at `root`: that it opens (info.json,
// tasks, the episodes table, every data file against the schema, contiguous frame_index and
// index = dataset_from_index + frame_index, episode ranges inside the data), that the totals
// in info.json match, that timestamp = frame_index / fps within 1e-4 s, that each episode's
// tasks name its frames' task, that every video's stream matches info.json and every frame
// decodes at from_timestamp + timestamp, that every frame of an image feature decodes at its
// declared size, and that meta/stats.json (or v2.1's
// episodes_stats.jsonl) gives every feature its statistics. Problems are collected, not thrown;
// when the dataset does not open, the reason is the only problem. At most `max_problems` are
// listed, then one line says how many more there were.
VerifyReport verify_lerobot_dataset(const std::filesystem::path& root, size_t max_problems = 50);

// Recomputes the statistics of every numeric and camera feature as the writer does (per
// episode, images sampled as LeRobot samples them, then aggregated). Decodes the sampled
// camera frames; throws fibertune::Error as LeRobotDataset::get does.
StatsTable compute_dataset_stats(const LeRobotDataset& dataset);

}  // namespace fibertune
