// Small synthetic LeRobot datasets for the writer, reader and CLI tests: a few short episodes
// of a 6-d state, a 4-d action and one 64x64 camera (SVT-AV1's smallest) whose pictures are smooth gradients with a
// square that moves by a few pixels per frame (so that a frame differs visibly from its
// neighbours and survives AV1 at CRF 30 above 35 dB).
#pragma once

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <filesystem>
#include <limits>
#include <string>
#include <vector>

#include "core/error.h"
#include "data/episode.h"
#include "data/lerobot/info.h"
#include "data/lerobot/writer.h"
#include "support/test_support.h"

// Camera tests need FFmpeg; in a build without it they say so and skip.
#ifdef FIBERTUNE_TEST_HAVE_VIDEO
#define FIBERTUNE_SKIP_WITHOUT_VIDEO() (void)0
#else
#define FIBERTUNE_SKIP_WITHOUT_VIDEO() GTEST_SKIP() << "fibertune_video was built without FFmpeg"
#endif

namespace fibertune::testing {

inline constexpr int64_t kWidth = 64;
inline constexpr int64_t kHeight = 64;
inline const std::string kCamera = "observation.images.front";

inline std::vector<FeatureSpec> small_features(bool camera = true) {
  std::vector<FeatureSpec> f = {
      {"observation.state", FeatureType::kFloat32, {6}, {"j0", "j1", "j2", "j3", "j4", "gripper"}, nullptr},
      {"action", FeatureType::kFloat32, {4}, {}, nullptr},
  };
  if (camera) f.push_back({kCamera, FeatureType::kVideo, {kHeight, kWidth, 3}, {}, nullptr});
  return f;
}

// Frame `i` of a sequence seeded by `seed`: [H, W, 3] uint8.
inline torch::Tensor synthetic_picture(int64_t seed, int64_t i) {
  auto y = torch::arange(kHeight, torch::kFloat).view({kHeight, 1}).expand({kHeight, kWidth});
  auto x = torch::arange(kWidth, torch::kFloat).view({1, kWidth}).expand({kHeight, kWidth});
  auto r = 60 + 2.0 * x + 10 * seed;
  auto g = 40 + 3.0 * y;
  auto b = 200 - 1.5 * x - y;
  auto img = torch::stack({r, g, b}, -1).clamp(0, 255);
  const int64_t cx = (6 + 3 * i + 5 * seed) % (kWidth - 12), cy = (4 + 2 * i) % (kHeight - 12);
  img.slice(0, cy, cy + 12).slice(1, cx, cx + 12).fill_(235);
  return img.round().to(torch::kByte);
}

// Episode `seed` of `length` frames; values are exact in float32 so round trips compare equal.
inline Episode synthetic_episode(int64_t seed, int64_t length, const std::string& task, bool camera = true) {
  Episode e;
  e.task = task;
  auto t = torch::arange(length, torch::kFloat).view({length, 1});
  e.features["observation.state"] = (t * 0.25 + torch::arange(6, torch::kFloat) + 100 * seed).contiguous();
  e.features["action"] = (-t * 0.5 + torch::arange(4, torch::kFloat) * 10 - seed).contiguous();
  if (camera) {
    std::vector<torch::Tensor> frames;
    for (int64_t i = 0; i < length; ++i) frames.push_back(synthetic_picture(seed, i));
    e.cameras[kCamera] = torch::stack(frames);
  }
  return e;
}

inline double psnr(const torch::Tensor& a, const torch::Tensor& b) {
  const double mse = (a.to(torch::kDouble) - b.to(torch::kDouble)).pow(2).mean().item<double>();
  return mse == 0 ? std::numeric_limits<double>::infinity() : 10 * std::log10(255.0 * 255.0 / mse);
}

// Writes episodes of the given lengths (tasks alternate between two) to `dir`.
inline void write_small_dataset(const std::filesystem::path& dir, const std::vector<int64_t>& lengths,
                                LeRobotWriterOptions options = {}, bool camera = true) {
  LeRobotWriter writer(dir, small_features(camera), options);
  for (size_t k = 0; k < lengths.size(); ++k)
    writer.add_episode(synthetic_episode(static_cast<int64_t>(k), lengths[k],
                                         k % 2 == 0 ? "pick up the red block" : "open the drawer", camera));
  writer.finish();
}

}  // namespace fibertune::testing
