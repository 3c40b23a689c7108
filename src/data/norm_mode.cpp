#include "data/norm_mode.h"

#include "core/error.h"

namespace fibertune {

std::string_view norm_mode_name(NormMode mode) {
  switch (mode) {
    case NormMode::kIdentity: return "IDENTITY";
    case NormMode::kMeanStd: return "MEAN_STD";
    case NormMode::kMinMax: return "MIN_MAX";
    case NormMode::kQuantiles: return "QUANTILES";
  }
  return "?";
}

NormMode parse_norm_mode(std::string_view name) {
  for (auto mode : {NormMode::kIdentity, NormMode::kMeanStd, NormMode::kMinMax, NormMode::kQuantiles})
    if (name == norm_mode_name(mode)) return mode;
  fail("unknown normalisation mode '", name, "' (expected IDENTITY, MEAN_STD, MIN_MAX or QUANTILES)");
}

const std::vector<std::string>& stat_names() {
  static const std::vector<std::string> kNames = {"min", "max", "mean", "std", "count",
                                                  "q01", "q10", "q50",  "q90", "q99"};
  return kNames;
}

}  // namespace fibertune
