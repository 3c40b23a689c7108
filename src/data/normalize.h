// Per-feature normalisation of state and action vectors, as LeRobot's pi0.5 processors do
// (ref: lerobot processor/normalize_processor.py), with exact inverses for decoding actions.
//
//   QUANTILES  x_hat = 2 (x - q01) / (q99 - q01) - 1, the denominator replaced by eps only where
//              it is exactly 0; no clipping. Inverse (x_hat + 1) (q99 - q01) / 2 + q01.
//   MEAN_STD   x_hat = (x - mean) / (std + eps).       Inverse x_hat (std + eps) + mean.
//   MIN_MAX    x_hat = 2 (x - min) / (max - min) - 1, zero-width ranges as for QUANTILES.
//   IDENTITY   unchanged.
// eps = 1e-8. Statistics broadcast over the leading dimensions: x [..., D] with stats [D].
#pragma once

#include <torch/torch.h>

#include <map>
#include <string>
#include <string_view>

#include "data/norm_mode.h"

namespace fibertune {

// The statistics LeRobot keeps per feature in meta/stats.json; any may be undefined when the
// file lacks it. Shapes: [D] for vectors, [C, 1, 1] for images.
struct FeatureStats {
  torch::Tensor min, max, mean, std, count, q01, q10, q50, q90, q99;
};

inline constexpr double kNormEps = 1e-8;

// x_hat for x [..., D]. Throws a one-line error naming `feature` when a statistic that `mode`
// needs is missing or its size differs from x's last dimension.
torch::Tensor normalize(const torch::Tensor& x, const FeatureStats& stats, NormMode mode, std::string_view feature);
torch::Tensor unnormalize(const torch::Tensor& x_hat, const FeatureStats& stats, NormMode mode,
                          std::string_view feature);

// Zero-pads the last dimension of x [..., D] to `size` (pi0.5 pads actions to 32 after
// normalisation); throws if D > size.
torch::Tensor pad_last_dim(const torch::Tensor& x, int64_t size, std::string_view feature);

// A feature name -> (mode, stats) table applied to a batch's named vectors.
class Normalizer {
 public:
  void add(const std::string& feature, NormMode mode, FeatureStats stats);
  bool has(std::string_view feature) const;
  // Features without an entry are an error: silently passing raw values through would train on
  // the wrong scale.
  torch::Tensor normalize(std::string_view feature, const torch::Tensor& x) const;
  torch::Tensor unnormalize(std::string_view feature, const torch::Tensor& x_hat) const;

 private:
  struct Entry {
    NormMode mode;
    FeatureStats stats;
  };
  const Entry& entry(std::string_view feature) const;
  std::map<std::string, Entry, std::less<>> entries_;
};

}  // namespace fibertune
