// Episode randomisation draws from the project's SplitMix64 (core/rng.h).
#pragma once

#include <cstdint>

#include "core/rng.h"

namespace fibertune::sim {

using Rng = SplitMix64;

// A seed for item `index` of stream `stream` derived from `base`, so episode seeds do not
// depend on the order in which episodes are run. Its own scheme rather than derive_key:
// every recorded dataset and evaluation seed in docs/ and assets/ was drawn with it.
inline uint64_t derive_seed(uint64_t base, uint64_t stream, uint64_t index) {
  Rng rng(base ^ (0xD1B54A32D192ED03ull * (stream + 1)) ^ (0x8CB92BA72F3D8DD7ull * (index + 1)));
  rng.next();
  return rng.next();
}

}  // namespace fibertune::sim
