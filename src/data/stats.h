// Feature statistics as LeRobot keeps them in meta/stats.json: for every feature `min`, `max`,
// `mean`, `std`, `count` and the quantiles `q01`, `q10`, `q50`, `q90`, `q99`.
//
// Vector features have [D] statistics over the frames; image and video features have
// per-channel [C, 1, 1] statistics over frames and pixels, on values scaled to [0, 1].
// `std` is the population standard deviation (NumPy's default, ddof = 0); quantiles interpolate
// linearly between order statistics (NumPy's default method).
#pragma once

#include <torch/torch.h>

#include <nlohmann/json.hpp>

#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "core/json.h"
#include "data/normalize.h"

namespace fibertune {

using StatsTable = std::map<std::string, FeatureStats>;

// Statistics of samples [N, D] (vectors) or [N, C, H, W] (images, already in [0, 1]).
FeatureStats compute_stats(const torch::Tensor& samples);

// Combines per-episode statistics into dataset statistics: min / max exactly, mean and std by
// pooling counts, means and variances exactly; quantiles as the count-weighted mean of the
// per-episode quantiles, an approximation (the one LeRobot's aggregate_stats makes).
FeatureStats aggregate_stats(const std::vector<FeatureStats>& parts);

// Nested JSON lists of numbers (any depth) -> a float64 tensor of that shape (a number -> a
// 0-dim tensor). Throws fibertune::Error naming `where` for a non-number or a ragged list.
torch::Tensor stat_tensor_from_json(const nlohmann::json& value, const std::string& where);
// A float64 tensor of the array's shape and values.
torch::Tensor stat_tensor(const json::NumberArray& array);
// A float64 copy of `t` as nested JSON lists (a 0-dim tensor as a number).
nlohmann::json stat_tensor_to_json(const torch::Tensor& t);

// Reads meta/stats.json. Every number list becomes a float64 tensor of the list's nested shape;
// an entry that is not a rectangular list of numbers is a one-line error naming the file,
// feature and statistic. Unknown statistic names are kept out; missing ones stay undefined.
StatsTable read_stats_json(const std::filesystem::path& path);

// Writes the table as meta/stats.json (atomically), each defined statistic as nested lists.
void write_stats_json(const std::filesystem::path& path, const StatsTable& stats);

// Accessor by name ("min", ..., "q99"); throws on an unknown name.
torch::Tensor& stat_by_name(FeatureStats& stats, const std::string& name);
const torch::Tensor& stat_by_name(const FeatureStats& stats, const std::string& name);

}  // namespace fibertune
