// Per-episode statistics as LeRobot computes them when it saves an episode, which the dataset
// statistics then aggregate. ref: lerobot datasets/compute_stats.py (compute_episode_stats,
// sample_indices, estimate_num_samples, auto_downsample_height_width).
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "data/stats.h"

namespace fibertune {

// The frames of an episode of `length` frames that image statistics look at: about
// length^0.75 of them (at least min(length, 100), at most 10,000), evenly spaced from the first
// to the last frame, rounded half to even as NumPy does.
std::vector<int64_t> image_stats_sample_indices(int64_t length);

// The sampled frames of `frames` [T, H, W, C] uint8 as [n, C, h, w] float64 in [0, 1], each
// frame strided down to about 150 pixels on its long side when that side is 300 or more.
torch::Tensor image_stats_samples(const torch::Tensor& frames);

// Already sampled frames [n, H, W, C] uint8 as image_stats_samples() returns them (the stride
// applied, [n, C, h, w] float64 in [0, 1]).
torch::Tensor image_stats_pixels(const torch::Tensor& sampled);

// Statistics of one episode: `numeric` features [T] or [T, D] over frames, and `cameras`
// [T, H, W, C] uint8 per channel ([C, 1, 1]) over the sampled frames and their pixels.
StatsTable episode_stats(const std::map<std::string, torch::Tensor>& numeric,
                         const std::map<std::string, torch::Tensor>& cameras);

}  // namespace fibertune
