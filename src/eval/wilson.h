// Binomial confidence intervals for success rates. ref: paper Table C.5 ("Wilson 95%
// confidence intervals for the binomial success metrics"); Wilson (1927).
#pragma once

#include <cstdint>
#include <string>

namespace fibertune::eval {

// The two-sided 95% normal quantile.
inline constexpr double kZ95 = 1.959963984540054;

struct Interval {
  double lo = 0;
  double hi = 0;
};

// The Wilson score interval for `successes` out of `trials` at normal quantile z, as
// proportions in [0, 1]. trials == 0 gives [0, 1]. Throws fibertune::Error if successes is
// negative or exceeds trials.
Interval wilson_interval(int64_t successes, int64_t trials, double z = kZ95);

// "k/n (pct%) [lo, hi]" with the Wilson 95% interval in percent, one decimal: the cell format
// of the evaluation tables.
std::string format_rate(int64_t successes, int64_t trials);

}  // namespace fibertune::eval
