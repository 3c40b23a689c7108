// A small deterministic random generator for episode randomisation. The standard library's
// distributions are implementation-defined, so the same seed could give different scenes
// with another standard library; SplitMix64 plus our own uniform mapping gives the same
// numbers everywhere.
#pragma once

#include <cstdint>

namespace fibertune::sim {

class Rng {
 public:
  explicit Rng(uint64_t seed) : state_(seed) {}

  // ref: Steele, Lea, Flood, "Fast splittable pseudorandom number generators" (SplitMix64).
  uint64_t next() {
    uint64_t z = (state_ += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  // Uniform in [0, 1) with 53 random bits.
  double uniform() { return static_cast<double>(next() >> 11) * 0x1.0p-53; }
  double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }

 private:
  uint64_t state_;
};

// A seed for item `index` of stream `stream` derived from `base`, so episode seeds do not
// depend on the order in which episodes are run.
inline uint64_t derive_seed(uint64_t base, uint64_t stream, uint64_t index) {
  Rng rng(base ^ (0xD1B54A32D192ED03ull * (stream + 1)) ^ (0x8CB92BA72F3D8DD7ull * (index + 1)));
  rng.next();
  return rng.next();
}

}  // namespace fibertune::sim
