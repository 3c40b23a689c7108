#include "data/batch_hash.h"

#include <cstring>

#include <fmt/format.h>

#include "core/rng.h"

namespace fibertune {
namespace {

// Mixes 8-byte words into the running hash; the tail is zero-padded and the length mixed in,
// so inputs that differ only by trailing zero bytes still differ.
uint64_t mix_bytes(uint64_t h, const unsigned char* data, size_t n) {
  size_t i = 0;
  for (; i + 8 <= n; i += 8) {
    uint64_t word;
    std::memcpy(&word, data + i, 8);
    h = splitmix64_mix(h ^ (word + kSplitMixGamma));
  }
  uint64_t tail = 0;
  if (n > i) std::memcpy(&tail, data + i, n - i);
  return splitmix64_mix(h ^ splitmix64_mix(tail ^ (static_cast<uint64_t>(n) << 3)));
}

uint64_t mix_word(uint64_t h, uint64_t word) { return splitmix64_mix(h ^ (word + kSplitMixGamma)); }

uint64_t mix_tensor(uint64_t h, const torch::Tensor& t) {
  if (!t.defined()) return mix_word(h, 0);
  const auto cpu = t.to(torch::kCPU).contiguous();
  h = mix_word(h, static_cast<uint64_t>(cpu.scalar_type()) + 1);
  h = mix_word(h, static_cast<uint64_t>(cpu.dim()));
  for (const auto s : cpu.sizes()) h = mix_word(h, static_cast<uint64_t>(s));
  return mix_bytes(h, static_cast<const unsigned char*>(cpu.data_ptr()), cpu.numel() * cpu.element_size());
}

}  // namespace

uint64_t batch_hash(const Batch& batch, uint64_t seed) {
  uint64_t h = mix_word(seed, 0x6261746368ULL);  // "batch"
  for (const auto* t : {&batch.images, &batch.image_masks, &batch.state, &batch.actions, &batch.action_is_pad,
                        &batch.indices, &batch.episode_indices, &batch.frame_indices})
    h = mix_tensor(h, *t);
  for (const auto& task : batch.tasks)
    h = mix_bytes(h, reinterpret_cast<const unsigned char*>(task.data()), task.size());
  h = mix_word(h, static_cast<uint64_t>(batch.state_dim));
  return mix_word(h, static_cast<uint64_t>(batch.action_dim));
}

std::string hash_hex(uint64_t hash) { return fmt::format("{:016x}", hash); }

}  // namespace fibertune
