// Reading a LeRobot dataset, codebase v3.0 (many episodes per data and video file, episodes
// table in meta/episodes/) or v2.1 (one parquet and one video per episode, episodes.jsonl,
// tasks.jsonl). ref: lerobot datasets/lerobot_dataset.py, dataset_metadata.py, utils.py.
//
// open() reads meta/ and the numeric columns of every data file into memory (a few floats
// per frame), checks them against info.json and the episodes table, and checks that every
// video file exists; camera frames are decoded on demand at `from_timestamp + timestamp` of the
// episode's video file (v2.1: from_timestamp = 0), within LeRobot's 1e-4 s tolerance, by a
// small pool of decoders per file so that each thread decodes with its own. get() is
// thread-safe.
//
// `image` features (PNG in the data files, Hugging Face datasets' Image with embedded bytes) are
// cameras too: their PNG bytes are read into memory by open() and decoded on demand, the frame
// at round(timestamp x fps); they need no video decoder. Images stored as paths only are refused.
//
// Statistics come from meta/stats.json, or for v2.1 without one, are aggregated from
// meta/episodes_stats.jsonl as LeRobot v2.1 does. Features of dtype `string` are listed in info()
// but not read.
#pragma once

#include <filesystem>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "data/episode.h"
#include "data/frame_source.h"
#include "data/lerobot/info.h"
#include "data/stats.h"

namespace fibertune {

struct LeRobotEpisode {
  int64_t episode_index = 0;
  int64_t length = 0;
  int64_t from = 0;  // dataset_from_index
  int64_t to = 0;    // dataset_to_index (one past the last frame)
  std::vector<std::string> tasks;
  std::filesystem::path data_file;
  struct Video {
    std::filesystem::path file;
    double from_timestamp = 0;
    double to_timestamp = 0;
  };
  std::map<std::string, Video> videos;  // by camera key
};

class LeRobotDataset final : public FrameSource {
 public:
  // Opens the dataset at `root`. Throws fibertune::Error naming the file (and field or row)
  // on a missing or malformed file, a feature whose dtype or shape disagrees with info.json,
  // or an episode table pointing outside the data.
  static std::unique_ptr<LeRobotDataset> open(const std::filesystem::path& root);
  ~LeRobotDataset() override;

  const std::filesystem::path& root() const;
  const LeRobotInfo& info() const;
  const StatsTable& stats() const;                // empty when meta/stats.json is absent
  const std::vector<std::string>& tasks() const;  // by task_index
  const LeRobotEpisode& episode(int64_t episode_index) const;
  int64_t num_episodes() const;

  // FrameSource
  int64_t num_frames() const override;
  const std::vector<EpisodeRange>& episodes() const override;
  std::vector<std::string> camera_keys() const override;
  FrameSample get(int64_t index, const DeltaIndices& deltas, const std::vector<std::string>& cameras) const override;

  // The in-memory column of numeric feature `key` (the default columns included: "timestamp",
  // "frame_index", "episode_index", "index", "task_index"), [N, *shape] in global frame order.
  // Throws fibertune::Error for a key that is not a numeric feature.
  const torch::Tensor& column(const std::string& key) const;

  // Every frame of one episode in memory, e.g. for conversion or statistics.
  Episode read_episode(int64_t episode_index) const;

 private:
  LeRobotDataset();
  class Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace fibertune
