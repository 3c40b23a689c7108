// A synthetic, deterministic in-memory FrameSource for the loader tests: a few short episodes,
// two small cameras, a state and an action vector whose values encode the frame they belong
// to, and frames that can be made to fail like a corrupt video frame.
#pragma once

#include <torch/torch.h>

#include <algorithm>
#include <atomic>
#include <set>
#include <string>
#include <vector>

#include "core/error.h"
#include "data/frame_source.h"

namespace fibertune::testing {

inline constexpr const char* kFront = "observation.images.front";  // [6, 8, 3]
inline constexpr const char* kWrist = "observation.images.wrist";  // [4, 4, 3]
inline constexpr int64_t kStateDim = 3;
inline constexpr int64_t kActionDim = 2;

// State of frame i: {i, i + 0.5, -i}; action of frame i: {10 i, 10 i + 1}.
inline torch::Tensor state_of(int64_t i) {
  return torch::tensor({static_cast<float>(i), static_cast<float>(i) + 0.5f, -static_cast<float>(i)});
}
inline torch::Tensor action_of(int64_t i) {
  return torch::tensor({10.0f * static_cast<float>(i), 10.0f * static_cast<float>(i) + 1.0f});
}
// Pixel (y, x, c) of camera `cam` (0 front, 1 wrist) at frame i.
inline torch::Tensor image_of(int64_t i, int cam, int64_t h, int64_t w) {
  auto y = torch::arange(h).view({h, 1, 1}), x = torch::arange(w).view({1, w, 1}), c = torch::arange(3).view({1, 1, 3});
  return ((i * 7 + y * 31 + x * 5 + c * 67 + cam * 101) % 256).to(torch::kByte);
}

class MemorySource final : public FrameSource {
 public:
  // Episodes with the given lengths, indexed first_episode, first_episode + 1, ...
  explicit MemorySource(std::vector<int64_t> lengths = {5, 3, 7, 4, 6}, int64_t first_episode = 0) {
    int64_t from = 0;
    for (size_t e = 0; e < lengths.size(); ++e) {
      episodes_.push_back({first_episode + static_cast<int64_t>(e), from, from + lengths[e]});
      from += lengths[e];
    }
    num_frames_ = from;
  }

  // get() of these frames throws like a decoder meeting a corrupt frame.
  std::set<int64_t> failing;
  // Counts get() calls, to see that the workers stop.
  mutable std::atomic<int64_t> calls{0};

  int64_t num_frames() const override { return num_frames_; }
  const std::vector<EpisodeRange>& episodes() const override { return episodes_; }
  std::vector<std::string> camera_keys() const override { return {kFront, kWrist}; }

  FrameSample get(int64_t index, const DeltaIndices& deltas, const std::vector<std::string>& cameras) const override {
    ++calls;
    check(index >= 0 && index < num_frames_, "memory source: frame ", index, " out of range");
    if (failing.count(index)) fail("video memory.mp4: cannot decode frame ", index, " (corrupt packet)");
    const auto& ep = *std::find_if(episodes_.begin(), episodes_.end(),
                                   [&](const EpisodeRange& r) { return index >= r.from && index < r.to; });
    FrameSample s;
    s.index = index;
    s.episode_index = ep.episode_index;
    s.frame_index = index - ep.from;
    s.timestamp = static_cast<double>(s.frame_index) / 30.0;
    s.task = "task of episode " + std::to_string(ep.episode_index);
    auto feature = [&](const std::string& key, auto value_of) {
      const auto it = deltas.find(key);
      if (it == deltas.end()) {
        s.features[key] = value_of(index);
        return;
      }
      std::vector<torch::Tensor> rows;
      auto pad = torch::zeros({static_cast<int64_t>(it->second.size())}, torch::kBool);
      for (size_t k = 0; k < it->second.size(); ++k) {
        const int64_t q = index + it->second[k];
        pad[static_cast<int64_t>(k)] = q < ep.from || q >= ep.to;
        rows.push_back(value_of(std::clamp(q, ep.from, ep.to - 1)));
      }
      s.features[key] = torch::stack(rows);
      s.is_pad[key + "_is_pad"] = pad;
    };
    feature("observation.state", state_of);
    feature("action", action_of);
    for (const auto& cam : cameras) {
      check(cam == kFront || cam == kWrist, "memory source: no camera ", cam);
      s.cameras[cam] = cam == kFront ? image_of(index, 0, 6, 8) : image_of(index, 1, 4, 4);
    }
    return s;
  }

 private:
  std::vector<EpisodeRange> episodes_;
  int64_t num_frames_ = 0;
};

}  // namespace fibertune::testing
