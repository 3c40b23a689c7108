// A 64-bit fingerprint of a batch's content, so that a controlled comparison can check that its
// arms saw identical batches in the same order (the trainer records one per optimiser step in
// metrics.jsonl as `batch_hash`). Equal content gives equal hashes on every machine; a change
// of any pixel, state, action, pad flag, index or task string changes it (up to 2^-64 odds).
#pragma once

#include <cstdint>
#include <string>

#include "nn/batch.h"

namespace fibertune {

// Hashes every tensor's dtype, shape and bytes (moved to the CPU and made contiguous first)
// and every task string, into `seed`: hashing the micro-batches of a step in turn, each into
// the previous one's hash, fingerprints the step.
uint64_t batch_hash(const Batch& batch, uint64_t seed = 0);

// The hash as 16 lower-case hex digits (JSON numbers hold only 53 bits exactly).
std::string hash_hex(uint64_t hash);

}  // namespace fibertune
