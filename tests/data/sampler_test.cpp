// The loader's order: SplitMix64 against its reference outputs, unbiased bounded draws,
// per-epoch permutations and batches that cover every frame once.
#include <gtest/gtest.h>

#include <algorithm>
#include <numeric>
#include <set>

#include "core/error.h"
#include "data/sampler.h"

namespace fibertune {
namespace {

TEST(SplitMix64, MatchesTheReferenceStream) {
  // ref: Vigna's splitmix64.c started at x = 0 (values also listed in the xoshiro test suites).
  SplitMix64 rng(0);
  EXPECT_EQ(rng.next(), 0xe220a8397b1dcdafULL);
  EXPECT_EQ(rng.next(), 0x6e789e6aa1b965f4ULL);
  EXPECT_EQ(rng.next(), 0x06c45d188009454fULL);
  // Counter-based: output i is a function of state + (i + 1) * gamma alone.
  EXPECT_EQ(splitmix64_mix(0 + 3 * kSplitMixGamma), 0x06c45d188009454fULL);
}

TEST(SplitMix64, BelowIsInRangeAndUniform) {
  SplitMix64 rng(42);
  constexpr uint64_t kBound = 7;
  constexpr int kDraws = 70000;
  std::vector<int> counts(kBound, 0);
  for (int i = 0; i < kDraws; ++i) {
    const uint64_t v = rng.below(kBound);
    ASSERT_LT(v, kBound);
    ++counts[v];
  }
  // Chi-square with 6 degrees of freedom; 22.46 is the 0.999 quantile.
  double chi2 = 0;
  const double expected = static_cast<double>(kDraws) / kBound;
  for (const int c : counts) chi2 += (c - expected) * (c - expected) / expected;
  EXPECT_LT(chi2, 22.46);
  EXPECT_EQ(SplitMix64(5).below(1), 0u);
}

TEST(DeriveKey, DependsOnEveryPartAndItsPosition) {
  std::set<uint64_t> keys;
  for (uint64_t a = 0; a < 20; ++a)
    for (uint64_t b = 0; b < 20; ++b) keys.insert(derive_key({a, b}));
  EXPECT_EQ(keys.size(), 400u);
  EXPECT_NE(derive_key({1, 2}), derive_key({2, 1}));
  EXPECT_NE(derive_key({1}), derive_key({1, 0}));
  EXPECT_EQ(derive_key({7, 8, 9}), derive_key({7, 8, 9}));
}

TEST(EpochPermutation, IsAPermutationThatChangesWithEpochAndSeed) {
  const auto p = epoch_permutation(100, 1, 0, true);
  auto sorted = p;
  std::sort(sorted.begin(), sorted.end());
  std::vector<int64_t> iota(100);
  std::iota(iota.begin(), iota.end(), 0);
  EXPECT_EQ(sorted, iota);
  EXPECT_NE(p, iota);
  EXPECT_EQ(p, epoch_permutation(100, 1, 0, true));
  EXPECT_NE(p, epoch_permutation(100, 1, 1, true));
  EXPECT_NE(p, epoch_permutation(100, 2, 0, true));
  EXPECT_EQ(epoch_permutation(100, 1, 3, false), iota);
  EXPECT_TRUE(epoch_permutation(0, 1, 0, true).empty());
}

TEST(EpochPermutation, EveryPositionIsEquallyLikelyFirst) {
  // Over many epochs the first element is uniform over 0..4 (Fisher-Yates without bias).
  std::vector<int> first(5, 0);
  constexpr int kEpochs = 5000;
  for (int e = 0; e < kEpochs; ++e) ++first[static_cast<size_t>(epoch_permutation(5, 9, e, true)[0])];
  double chi2 = 0;
  for (const int c : first) chi2 += (c - kEpochs / 5.0) * (c - kEpochs / 5.0) / (kEpochs / 5.0);
  EXPECT_LT(chi2, 18.47);  // 4 degrees of freedom, 0.999 quantile
}

TEST(BatchSampler, BatchesCoverEachFrameOncePerEpoch) {
  std::vector<int64_t> frames;
  for (int64_t i = 0; i < 23; ++i) frames.push_back(100 + 2 * i);
  BatchSampler keep(frames, {.batch_size = 5, .seed = 3, .shuffle = true, .drop_last = false});
  BatchSampler drop(frames, {.batch_size = 5, .seed = 3, .shuffle = true, .drop_last = true});
  EXPECT_EQ(keep.batches_per_epoch(), 5);
  EXPECT_EQ(drop.batches_per_epoch(), 4);
  for (int64_t epoch = 0; epoch < 3; ++epoch) {
    std::multiset<int64_t> seen;
    for (int64_t b = 0; b < keep.batches_per_epoch(); ++b) {
      const auto batch = keep.batch(epoch, b);
      EXPECT_EQ(batch.size(), b < 4 ? 5u : 3u);
      seen.insert(batch.begin(), batch.end());
      // drop_last changes only the batch count, not the order.
      if (b < drop.batches_per_epoch()) {
        EXPECT_EQ(batch, drop.batch(epoch, b));
      }
    }
    EXPECT_EQ(std::vector<int64_t>(seen.begin(), seen.end()), frames);
  }
  // Out-of-order queries (a resumed run) give the same batches.
  BatchSampler again(frames, {.batch_size = 5, .seed = 3, .shuffle = true, .drop_last = false});
  EXPECT_EQ(again.batch(2, 1), keep.batch(2, 1));
  EXPECT_EQ(again.batch(0, 4), keep.batch(0, 4));
}

TEST(BatchSampler, RejectsWhatCannotMakeABatch) {
  EXPECT_THROW(BatchSampler({}, {}), Error);
  EXPECT_THROW(BatchSampler({1, 2}, {.batch_size = 0}), Error);
  try {
    BatchSampler({1, 2, 3}, {.batch_size = 4, .drop_last = true});
    FAIL();
  } catch (const Error& e) {
    EXPECT_STREQ(e.what(), "loader: the selected episodes hold 3 frames, fewer than one batch of 4 with drop_last");
  }
  BatchSampler s({1, 2, 3}, {.batch_size = 2});
  EXPECT_THROW(s.batch(0, 1), Error);
  EXPECT_THROW(s.batch(-1, 0), Error);
}

}  // namespace
}  // namespace fibertune
