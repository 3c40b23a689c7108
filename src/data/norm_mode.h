// The names of normalisation: the modes LeRobot's processors apply per feature and the statistics
// meta/stats.json keeps (data/normalize.h and data/stats.h compute with them). Torch-free.
#pragma once

#include <string>
#include <string_view>
#include <vector>

namespace fibertune {

enum class NormMode { kIdentity, kMeanStd, kMinMax, kQuantiles };

std::string_view norm_mode_name(NormMode mode);   // "IDENTITY", "MEAN_STD", "MIN_MAX", "QUANTILES"
NormMode parse_norm_mode(std::string_view name);  // throws on an unknown name

// The statistic names in file order: min, max, mean, std, count, q01, q10, q50, q90, q99.
const std::vector<std::string>& stat_names();

}  // namespace fibertune
