#include "data/sampler.h"

#include <algorithm>
#include <numeric>
#include <utility>

#include "core/error.h"

namespace fibertune {

std::vector<int64_t> epoch_permutation(int64_t n, uint64_t seed, int64_t epoch, bool shuffle) {
  check(n >= 0, "epoch_permutation: negative length ", n);
  std::vector<int64_t> order(static_cast<size_t>(n));
  std::iota(order.begin(), order.end(), int64_t{0});
  if (!shuffle) return order;
  SplitMix64 rng(derive_key({seed, static_cast<uint64_t>(RngStream::kOrder), static_cast<uint64_t>(epoch)}));
  for (int64_t i = n - 1; i > 0; --i) {
    const auto j = static_cast<int64_t>(rng.below(static_cast<uint64_t>(i) + 1));
    std::swap(order[static_cast<size_t>(i)], order[static_cast<size_t>(j)]);
  }
  return order;
}

BatchSampler::BatchSampler(std::vector<int64_t> frames, BatchSamplerOptions options)
    : frames_(std::move(frames)), options_(options) {
  check(!frames_.empty(), "loader: the selected episodes hold no frames");
  check(options_.batch_size >= 1, "loader: batch_size must be at least 1, got ", options_.batch_size);
  const auto n = static_cast<int64_t>(frames_.size());
  batches_per_epoch_ =
      options_.drop_last ? n / options_.batch_size : (n + options_.batch_size - 1) / options_.batch_size;
  check(batches_per_epoch_ > 0, "loader: the selected episodes hold ", n, " frames, fewer than one batch of ",
        options_.batch_size, " with drop_last");
}

const std::vector<int64_t>& BatchSampler::permutation(int64_t epoch) {
  auto it = cache_.find(epoch);
  if (it != cache_.end()) return it->second;
  // Keep the epoch being finished and the one being started; prefetching crosses that boundary.
  while (cache_.size() >= 2) cache_.erase(cache_.begin());
  it = cache_.emplace(epoch, epoch_permutation(num_frames(), options_.seed, epoch, options_.shuffle)).first;
  return it->second;
}

std::vector<int64_t> BatchSampler::batch(int64_t epoch, int64_t batch) {
  check(epoch >= 0, "loader: negative epoch ", epoch);
  check(batch >= 0 && batch < batches_per_epoch_, "loader: batch ", batch, " outside the epoch's ", batches_per_epoch_,
        " batches");
  const auto& order = permutation(epoch);
  const int64_t begin = batch * options_.batch_size;
  const int64_t end = std::min(begin + options_.batch_size, num_frames());
  std::vector<int64_t> out;
  out.reserve(static_cast<size_t>(end - begin));
  for (int64_t i = begin; i < end; ++i) out.push_back(frames_[static_cast<size_t>(order[static_cast<size_t>(i)])]);
  return out;
}

}  // namespace fibertune
