// Wall-clock helpers shared by the bench subcommands.
#pragma once

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

namespace fibertune::bench {

// Peak memory (nn/device.h) for a table: whole MiB, or "n/a" where the device cannot tell.
inline std::string peak_mib(const std::optional<uint64_t>& bytes) {
  if (!bytes) return "n/a";
  return std::to_string(std::llround(static_cast<double>(*bytes) / (1 << 20)));
}

// Seconds f() takes, on the steady clock.
inline double seconds(const std::function<void()>& f) {
  const auto start = std::chrono::steady_clock::now();
  f();
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

// The upper median of v (v non-empty).
inline double median(std::vector<double> v) {
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

}  // namespace fibertune::bench
