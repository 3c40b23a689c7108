#include "data/normalize.h"

#include "core/error.h"

namespace fibertune {
namespace {

struct Affine {
  torch::Tensor shift, scale;  // x_hat = (x - shift) / scale
};

const torch::Tensor& require(const torch::Tensor& stat, const char* name, const torch::Tensor& x,
                             std::string_view feature) {
  check(stat.defined(), "normalisation of '", feature, "': stats lack '", name, "'");
  check(stat.numel() == x.size(-1), "normalisation of '", feature, "': stats '", name, "' has ", stat.numel(),
        " values, the feature has ", x.size(-1));
  return stat;
}

// The range [lo, hi] mapped to [-1, 1]: shift = lo + half-width, scale = half-width, with a
// zero width replaced by eps (LeRobot replaces the denominator only where it is exactly 0).
Affine range_affine(const torch::Tensor& lo, const torch::Tensor& hi, const torch::Tensor& x) {
  const auto lo_x = lo.to(x.options()).reshape({-1});
  auto width = hi.to(x.options()).reshape({-1}) - lo_x;
  width = torch::where(width == 0, torch::full_like(width, kNormEps), width);
  return {lo_x + width / 2, width / 2};
}

Affine affine_for(const torch::Tensor& x, const FeatureStats& s, NormMode mode, std::string_view feature) {
  check(x.dim() >= 1, "normalisation of '", feature, "': expected [..., D], got a scalar");
  switch (mode) {
    case NormMode::kMeanStd:
      return {require(s.mean, "mean", x, feature).to(x.options()).reshape({-1}),
              require(s.std, "std", x, feature).to(x.options()).reshape({-1}) + kNormEps};
    case NormMode::kMinMax:
      return range_affine(require(s.min, "min", x, feature), require(s.max, "max", x, feature), x);
    case NormMode::kQuantiles:
      return range_affine(require(s.q01, "q01", x, feature), require(s.q99, "q99", x, feature), x);
    case NormMode::kIdentity: break;
  }
  return {};
}

}  // namespace

torch::Tensor normalize(const torch::Tensor& x, const FeatureStats& stats, NormMode mode, std::string_view feature) {
  if (mode == NormMode::kIdentity) return x;
  const auto a = affine_for(x, stats, mode, feature);
  return (x - a.shift) / a.scale;
}

torch::Tensor unnormalize(const torch::Tensor& x_hat, const FeatureStats& stats, NormMode mode,
                          std::string_view feature) {
  if (mode == NormMode::kIdentity) return x_hat;
  const auto a = affine_for(x_hat, stats, mode, feature);
  return x_hat * a.scale + a.shift;
}

torch::Tensor pad_last_dim(const torch::Tensor& x, int64_t size, std::string_view feature) {
  check(x.dim() >= 1 && x.size(-1) <= size, "padding '", feature, "': ", x.dim() ? x.size(-1) : 0,
        " values do not fit the policy's ", size);
  if (x.size(-1) == size) return x;
  return torch::constant_pad_nd(x, {0, size - x.size(-1)}, 0);
}

void Normalizer::add(const std::string& feature, NormMode mode, FeatureStats stats) {
  entries_.insert_or_assign(feature, Entry{mode, std::move(stats)});
}

bool Normalizer::has(std::string_view feature) const { return entries_.find(feature) != entries_.end(); }

const Normalizer::Entry& Normalizer::entry(std::string_view feature) const {
  const auto it = entries_.find(feature);
  check(it != entries_.end(), "no normalisation configured for feature '", feature, "'");
  return it->second;
}

torch::Tensor Normalizer::normalize(std::string_view feature, const torch::Tensor& x) const {
  const auto& e = entry(feature);
  return fibertune::normalize(x, e.stats, e.mode, feature);
}

torch::Tensor Normalizer::unnormalize(std::string_view feature, const torch::Tensor& x_hat) const {
  const auto& e = entry(feature);
  return fibertune::unnormalize(x_hat, e.stats, e.mode, feature);
}

}  // namespace fibertune
