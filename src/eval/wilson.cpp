#include "eval/wilson.h"

#include <algorithm>
#include <cmath>

#include <fmt/format.h>

#include "core/error.h"

namespace fibertune::eval {

Interval wilson_interval(int64_t successes, int64_t trials, double z) {
  check(trials >= 0 && successes >= 0 && successes <= trials, "wilson interval: ", successes, " successes out of ",
        trials, " trials");
  if (trials == 0) return {0, 1};
  const double n = static_cast<double>(trials);
  const double p = static_cast<double>(successes) / n;
  const double z2 = z * z;
  const double denom = 1 + z2 / n;
  const double centre = (p + z2 / (2 * n)) / denom;
  const double half = z / denom * std::sqrt(p * (1 - p) / n + z2 / (4 * n * n));
  return {std::max(0.0, centre - half), std::min(1.0, centre + half)};
}

std::string format_rate(int64_t k, int64_t n) {
  const Interval ci = wilson_interval(k, n);
  const double percent = n ? 100.0 * static_cast<double>(k) / static_cast<double>(n) : 0.0;
  return fmt::format("{}/{} ({:.1f}%) [{:.1f}, {:.1f}]", k, n, percent, 100 * ci.lo, 100 * ci.hi);
}

}  // namespace fibertune::eval
