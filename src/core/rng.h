// The project's one random generator and its one key derivation. The standard library's
// engines and distributions are implementation-defined in places, so a seed could give other
// numbers with another standard library; SplitMix64 and the mappings below give the same
// numbers everywhere, and LibTorch's generators are seeded from them (never from their own
// global state).
//
// ref: Steele, Lea, Flood, "Fast splittable pseudorandom number generators" (OOPSLA 2014);
// Vigna's splitmix64.c. Output i of a generator started at `state` is
// splitmix64_mix(state + (i + 1) * kSplitMixGamma): every output is a bijective mix of its
// counter, so any position of the stream can be computed directly.
//
// Keys: derive_key({seed, stream, i, ...}) mixes each part into a running key, so the keys of
// different tuples are unrelated; a subsystem names its streams (RngStream below, or a
// constant of its own) so that one user seed feeds independent streams. Two older schemes
// remain because recorded data and published results depend on their exact numbers:
// sim::derive_seed (episode seeds, sim/rng.h) and augment_seed (data/augment.h).
#pragma once

#include <cstdint>
#include <initializer_list>

namespace fibertune {

inline constexpr uint64_t kSplitMixGamma = 0x9e3779b97f4a7c15ULL;

constexpr uint64_t splitmix64_mix(uint64_t z) {
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

// A sequential view of the SplitMix64 stream started at `state`.
class SplitMix64 {
 public:
  explicit constexpr SplitMix64(uint64_t state) : state_(state) {}
  constexpr uint64_t next() { return splitmix64_mix(state_ += kSplitMixGamma); }
  // Uniform in [0, bound) without modulo bias (Lemire's multiply-and-reject); bound > 0.
  uint64_t below(uint64_t bound);
  // Uniform in [0, 1) with 53 random bits, and in [lo, hi).
  double uniform() { return static_cast<double>(next() >> 11) * 0x1.0p-53; }
  double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }

 private:
  uint64_t state_;
};

// The training data's and trainer's streams under one run seed.
enum class RngStream : uint64_t { kOrder = 1, kSplit = 2, kAugment = 3, kFlow = 4, kValidation = 5 };

// A 64-bit key from a sequence of integers (seed, stream, epoch, ...).
uint64_t derive_key(std::initializer_list<uint64_t> parts);

}  // namespace fibertune
