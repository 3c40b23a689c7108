#include "data/lerobot/episode_stats.h"

#include <algorithm>
#include <cmath>

#include "core/error.h"

namespace fibertune {

std::vector<int64_t> image_stats_sample_indices(int64_t length) {
  check(length > 0, "image statistics: episode has no frames");
  // ref: compute_stats.py estimate_num_samples(min_num_samples=100, max_num_samples=10_000, power=0.75)
  const int64_t min_samples = std::min<int64_t>(length, 100);
  const auto powered = static_cast<int64_t>(std::pow(static_cast<double>(length), 0.75));
  const int64_t n = std::max(min_samples, std::min<int64_t>(powered, 10000));
  // ref: sample_indices: np.round(np.linspace(0, data_len - 1, num_samples)).astype(int)
  std::vector<int64_t> out(static_cast<size_t>(n));
  const double step = n > 1 ? static_cast<double>(length - 1) / static_cast<double>(n - 1) : 0.0;
  for (int64_t i = 0; i < n; ++i) {
    // np.linspace computes start + i * step and pins the last sample to the stop value.
    const double x = i == n - 1 && n > 1 ? static_cast<double>(length - 1) : static_cast<double>(i) * step;
    out[static_cast<size_t>(i)] = static_cast<int64_t>(std::nearbyint(x));  // half to even
  }
  return out;
}

torch::Tensor image_stats_pixels(const torch::Tensor& sampled) {
  check(sampled.dim() == 4 && sampled.scalar_type() == torch::kByte,
        "image statistics: expected frames [T, H, W, C] uint8, got ", sampled.sizes(), " ", sampled.scalar_type());
  auto picked = sampled;
  const int64_t height = sampled.size(1), width = sampled.size(2);
  // ref: auto_downsample_height_width(target_size=150, max_size_threshold=300)
  if (std::max(height, width) >= 300) {
    const int64_t factor = width > height ? width / 150 : height / 150;
    picked = picked.slice(1, 0, height, factor).slice(2, 0, width, factor);
  }
  return picked.permute({0, 3, 1, 2}).to(torch::kDouble) / 255.0;
}

torch::Tensor image_stats_samples(const torch::Tensor& frames) {
  check(frames.dim() == 4 && frames.scalar_type() == torch::kByte,
        "image statistics: expected frames [T, H, W, C] uint8, got ", frames.sizes(), " ", frames.scalar_type());
  const auto indices = image_stats_sample_indices(frames.size(0));
  return image_stats_pixels(frames.index_select(0, torch::tensor(indices, torch::kLong)));
}

StatsTable episode_stats(const std::map<std::string, torch::Tensor>& numeric,
                         const std::map<std::string, torch::Tensor>& cameras) {
  StatsTable out;
  for (const auto& [key, x] : numeric) {
    check(x.dim() >= 1 && x.size(0) > 0, "statistics of '", key, "': no frames");
    out.emplace(key, compute_stats(x.reshape({x.size(0), -1})));
  }
  for (const auto& [key, frames] : cameras) out.emplace(key, compute_stats(image_stats_samples(frames)));
  return out;
}

}  // namespace fibertune
