#include "core/rng.h"

namespace fibertune {

uint64_t SplitMix64::below(uint64_t bound) {
  // ref: Lemire, "Fast random integer generation in an interval" (2019), algorithm 5.
  unsigned __int128 m = static_cast<unsigned __int128>(next()) * bound;
  auto low = static_cast<uint64_t>(m);
  if (low < bound) {
    const uint64_t threshold = (0 - bound) % bound;  // 2^64 mod bound
    while (low < threshold) {
      m = static_cast<unsigned __int128>(next()) * bound;
      low = static_cast<uint64_t>(m);
    }
  }
  return static_cast<uint64_t>(m >> 64);
}

uint64_t derive_key(std::initializer_list<uint64_t> parts) {
  uint64_t key = 0x666962657274e65ULL;  // an arbitrary non-zero start
  for (const uint64_t part : parts) key = splitmix64_mix(key ^ splitmix64_mix(part + kSplitMixGamma));
  return key;
}

}  // namespace fibertune
