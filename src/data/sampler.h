// The order in which the loader visits frames: a permutation per epoch drawn from a small
// counter-based generator keyed by (seed, epoch), so that batch b of epoch e is a pure function
// of (frames, batch size, seed, e, b). It does not depend on LibTorch's global generator, on
// how many epochs came before, or on which thread asks. Two runs with the same seed (the two
// arms of a controlled comparison, or a run and its resumption) see identical batches.
#pragma once

#include <cstdint>
#include <map>
#include <vector>

#include "core/rng.h"

namespace fibertune {

// The positions 0 .. n-1 in the order of epoch `epoch`: a Fisher-Yates shuffle driven by
// SplitMix64(derive_key({seed, kOrder, epoch})), or the identity when `shuffle` is false.
std::vector<int64_t> epoch_permutation(int64_t n, uint64_t seed, int64_t epoch, bool shuffle);

struct BatchSamplerOptions {
  int64_t batch_size = 8;
  uint64_t seed = 0;
  bool shuffle = true;
  // Drop an epoch's last partial batch, so every batch has batch_size samples.
  bool drop_last = true;
};

// Splits each epoch's permutation of `frames` into consecutive batches.
// Not thread-safe (it caches the last epochs' permutations); the loader calls it under a lock.
class BatchSampler {
 public:
  // `frames`: the global frame indices to draw from, e.g. every frame of the training episodes.
  // Throws fibertune::Error when frames is empty, batch_size < 1, or drop_last leaves no batch.
  BatchSampler(std::vector<int64_t> frames, BatchSamplerOptions options);

  int64_t batches_per_epoch() const { return batches_per_epoch_; }
  int64_t num_frames() const { return static_cast<int64_t>(frames_.size()); }
  const BatchSamplerOptions& options() const { return options_; }

  // The global frame indices of batch `batch` of epoch `epoch` (batch_size of them, fewer only
  // for the last batch of an epoch without drop_last). Throws on a batch outside the epoch or a
  // negative epoch.
  std::vector<int64_t> batch(int64_t epoch, int64_t batch);

 private:
  const std::vector<int64_t>& permutation(int64_t epoch);

  std::vector<int64_t> frames_;
  BatchSamplerOptions options_;
  int64_t batches_per_epoch_ = 0;
  std::map<int64_t, std::vector<int64_t>> cache_;  // epoch -> permutation, at most two
};

}  // namespace fibertune
