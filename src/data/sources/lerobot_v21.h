// A LeRobot dataset read through LeRobotDataset (codebase v2.1: one parquet and one video per
// episode; v3.0 works too) as a source of episodes, for rewriting as LeRobot v3.0.
// ref: lerobot scripts/convert_dataset_v21_to_v30.py — the same features, fps, robot_type,
// tasks and episode order; statistics are recomputed by the writer; camera frames are
// decoded and re-encoded (so they pass through the codec once more).
#pragma once

#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "data/lerobot/dataset.h"
#include "data/sources/episode_source.h"

namespace fibertune {

class LeRobotV21Source final : public EpisodeSource {
 public:
  // Opens the dataset at `root` (LeRobotDataset::open's errors).
  explicit LeRobotV21Source(const std::filesystem::path& root);

  int64_t num_episodes() const override;
  // info.json's features without the default frame columns (timestamp, frame_index,
  // episode_index, index, task_index), which the writer adds back. Video features keep
  // their shape; their info block is left to the writer.
  const std::vector<FeatureSpec>& features() const override { return features_; }
  double fps() const override;
  std::string robot_type() const override;
  std::string describe(int64_t i) const override;
  // Episode i in the dataset's episode order, all frames decoded.
  Episode read_episode(int64_t i) const override;

  const LeRobotDataset& dataset() const { return *dataset_; }

 private:
  std::unique_ptr<LeRobotDataset> dataset_;
  std::vector<FeatureSpec> features_;
};

}  // namespace fibertune
