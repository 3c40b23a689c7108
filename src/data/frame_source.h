// The seam between datasets and the training loader: a finite, random-access sequence of
// frames grouped into episodes. LeRobotDataset implements it; tests implement it in memory.
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace fibertune {

// Which frames around the queried one to return for a feature, as LeRobot's
// delta_timestamps: offsets in frames, e.g. {0, 1, ..., 49} for a 50-step action chunk.
using DeltaIndices = std::map<std::string, std::vector<int64_t>>;

// One sample: a frame and, for the features with delta indices, its neighbours.
struct FrameSample {
  int64_t index = 0;  // global frame index
  int64_t episode_index = 0;
  int64_t frame_index = 0;  // within the episode
  double timestamp = 0;     // seconds from the episode start
  std::string task;
  // Non-visual features: [...] for a plain feature, [K, ...] for one with K delta indices.
  // Offsets past either end of the episode repeat the nearest frame of the episode
  // (LeRobot's clamping) and are flagged in `is_pad`.
  std::map<std::string, torch::Tensor> features;
  // For each feature with delta indices: "<key>_is_pad" -> [K] bool.
  std::map<std::string, torch::Tensor> is_pad;
  // Decoded cameras, [H, W, 3] uint8 (only those asked for).
  std::map<std::string, torch::Tensor> cameras;
};

struct EpisodeRange {
  int64_t episode_index = 0;
  int64_t from = 0;  // first global frame index
  int64_t to = 0;    // one past the last
};

class FrameSource {
 public:
  virtual ~FrameSource() = default;
  virtual int64_t num_frames() const = 0;
  virtual const std::vector<EpisodeRange>& episodes() const = 0;
  virtual std::vector<std::string> camera_keys() const = 0;
  // The sample at global `index`. Must be safe to call from several threads at once.
  // Throws fibertune::Error naming the file and frame on a read or decode failure.
  virtual FrameSample get(int64_t index, const DeltaIndices& deltas, const std::vector<std::string>& cameras) const = 0;
};

}  // namespace fibertune
