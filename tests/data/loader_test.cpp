// The training loader on an in-memory source: identical batches for any worker count, the
// order's properties, exact resumption, pi0.5's preprocessing numbers, camera masks, errors
// surfacing on the consumer, and a clean stop.
#include <gtest/gtest.h>

#include <ATen/CPUGeneratorImpl.h>
#include <ATen/Parallel.h>

#include <map>
#include <mutex>
#include <set>

#include "core/error.h"
#include "data/image_transforms.h"
#include "data/loader.h"
#include "data/sampler.h"
#include "memory_source.h"
#include "support/test_support.h"

namespace fibertune {
namespace {

using testing::action_of;
using testing::error_of;
using testing::image_of;
using testing::kFront;
using testing::kWrist;
using testing::MemorySource;
using testing::state_of;

// Episodes of 5, 3, 7, 4 and 6 frames: 25 frames.
constexpr int64_t kFrames = 25;

StatsTable quantile_stats() {
  StatsTable t;
  t["observation.state"].q01 = torch::tensor({0.0, 0.0, -30.0}, torch::kDouble);
  t["observation.state"].q99 = torch::tensor({30.0, 30.5, 0.0}, torch::kDouble);
  t["observation.state"].mean = torch::tensor({12.0, 12.5, -12.0}, torch::kDouble);
  t["observation.state"].std = torch::tensor({7.0, 7.0, 7.0}, torch::kDouble);
  t["action"].q01 = torch::tensor({0.0, 1.0}, torch::kDouble);
  t["action"].q99 = torch::tensor({200.0, 241.0}, torch::kDouble);
  return t;
}

LoaderOptions small_options() {
  LoaderOptions o;
  o.batch_size = 4;
  o.seed = 11;
  o.num_workers = 0;
  o.prefetch_batches = 3;
  o.image_size = 8;
  o.action_horizon = 4;
  o.max_state_dim = 5;
  o.max_action_dim = 4;
  o.stats = quantile_stats();
  return o;
}

std::shared_ptr<MemorySource> source() { return std::make_shared<MemorySource>(); }

std::vector<Batch> take(Loader& loader, int64_t n) {
  std::vector<Batch> out;
  for (int64_t i = 0; i < n; ++i) {
    auto b = loader.next();
    EXPECT_TRUE(b.has_value()) << "batch " << i;
    if (!b) break;
    out.push_back(std::move(*b));
  }
  return out;
}

std::vector<int64_t> indices_of(const Batch& b) {
  const auto t = b.indices.contiguous();
  return {t.data_ptr<int64_t>(), t.data_ptr<int64_t>() + t.numel()};
}

// Bit-identical, tensor by tensor.
void expect_same(const Batch& a, const Batch& b, const std::string& what) {
  SCOPED_TRACE(what);
  EXPECT_EQ(a.epoch, b.epoch);
  EXPECT_EQ(a.batch_in_epoch, b.batch_in_epoch);
  EXPECT_EQ(a.tasks, b.tasks);
  EXPECT_EQ(a.camera_names, b.camera_names);
  EXPECT_TRUE(torch::equal(a.images, b.images));
  EXPECT_TRUE(torch::equal(a.image_masks, b.image_masks));
  EXPECT_TRUE(torch::equal(a.state, b.state));
  EXPECT_TRUE(torch::equal(a.actions, b.actions));
  EXPECT_TRUE(torch::equal(a.action_is_pad, b.action_is_pad));
  EXPECT_TRUE(torch::equal(a.indices, b.indices));
  EXPECT_TRUE(torch::equal(a.episode_indices, b.episode_indices));
  EXPECT_TRUE(torch::equal(a.frame_indices, b.frame_indices));
}

TEST(Loader, SameBatchesForAnyWorkerCount) {
  auto o = small_options();
  Loader reference(source(), o);
  EXPECT_EQ(reference.batches_per_epoch(), 6);  // 25 frames, drop_last
  const auto expected = take(reference, 15);    // two and a half epochs
  for (const int workers : {1, 2, 4}) {
    o.num_workers = workers;
    Loader loader(source(), o);
    const auto got = take(loader, 15);
    ASSERT_EQ(got.size(), expected.size());
    for (size_t i = 0; i < got.size(); ++i)
      expect_same(got[i], expected[i], std::to_string(workers) + " workers, batch " + std::to_string(i));
  }
}

TEST(Loader, OrderChangesWithEpochAndSeed) {
  auto o = small_options();
  Loader a(source(), o);
  const auto epochs = take(a, 12);
  std::vector<int64_t> e0, e1;
  for (int i = 0; i < 6; ++i) {
    auto x = indices_of(epochs[i]), y = indices_of(epochs[i + 6]);
    e0.insert(e0.end(), x.begin(), x.end());
    e1.insert(e1.end(), y.begin(), y.end());
    EXPECT_EQ(epochs[i].epoch, 0);
    EXPECT_EQ(epochs[i + 6].epoch, 1);
    EXPECT_EQ(epochs[i].batch_in_epoch, i);
  }
  EXPECT_NE(e0, e1);
  o.seed = 12;
  Loader b(source(), o);
  std::vector<int64_t> other;
  for (const auto& batch : take(b, 6)) {
    auto x = indices_of(batch);
    other.insert(other.end(), x.begin(), x.end());
  }
  EXPECT_NE(e0, other);
  // Without shuffle: ascending frame order every epoch.
  o.shuffle = false;
  Loader c(source(), o);
  const auto plain = take(c, 7);
  EXPECT_EQ(indices_of(plain[0]), (std::vector<int64_t>{0, 1, 2, 3}));
  EXPECT_EQ(indices_of(plain[5]), (std::vector<int64_t>{20, 21, 22, 23}));
  EXPECT_EQ(indices_of(plain[6]), (std::vector<int64_t>{0, 1, 2, 3}));
}

TEST(Loader, EveryFrameOncePerEpoch) {
  auto o = small_options();
  o.drop_last = false;
  o.num_workers = 2;
  Loader loader(source(), o);
  EXPECT_EQ(loader.batches_per_epoch(), 7);
  for (int epoch = 0; epoch < 2; ++epoch) {
    std::multiset<int64_t> seen;
    for (const auto& b : take(loader, 7)) {
      const auto idx = indices_of(b);
      EXPECT_EQ(b.size(), b.batch_in_epoch < 6 ? 4 : 1);
      EXPECT_EQ(b.images.size(0), b.size());
      seen.insert(idx.begin(), idx.end());
    }
    std::vector<int64_t> all(kFrames);
    std::iota(all.begin(), all.end(), 0);
    EXPECT_EQ(std::vector<int64_t>(seen.begin(), seen.end()), all) << "epoch " << epoch;
  }
  // With drop_last, 24 distinct frames per epoch.
  o.drop_last = true;
  Loader dropping(source(), o);
  std::set<int64_t> seen;
  for (const auto& b : take(dropping, 6)) {
    const auto idx = indices_of(b);
    seen.insert(idx.begin(), idx.end());
  }
  EXPECT_EQ(seen.size(), 24u);
}

TEST(Loader, DrawsOnlyFromTheSelectedEpisodes) {
  auto o = small_options();
  o.episodes = {1, 3};  // frames 5..7 and 15..18
  o.drop_last = false;
  Loader loader(source(), o);
  EXPECT_EQ(loader.frames_per_epoch(), 7);
  std::set<int64_t> seen, episodes;
  for (const auto& b : take(loader, loader.batches_per_epoch())) {
    const auto idx = indices_of(b);
    seen.insert(idx.begin(), idx.end());
    for (int64_t i = 0; i < b.size(); ++i) episodes.insert(b.episode_indices[i].item<int64_t>());
  }
  EXPECT_EQ(seen, (std::set<int64_t>{5, 6, 7, 15, 16, 17, 18}));
  EXPECT_EQ(episodes, (std::set<int64_t>{1, 3}));
}

TEST(Loader, ResumeReproducesTheRest) {
  auto o = small_options();
  o.num_workers = 2;
  Loader uninterrupted(source(), o);
  const auto all = take(uninterrupted, 14);
  for (const int64_t k : {0, 3, 6, 11}) {
    o.num_workers = 2;
    Loader first(source(), o);
    take(first, k);
    const LoaderState state = first.state();
    EXPECT_EQ(state, (LoaderState{11, k / 6, k % 6, 4, kFrames}));
    // Through the checkpoint's JSON, into a loader with another worker count.
    const auto restored = loader_state_from_json(nlohmann::json::parse(to_json(state).dump()));
    EXPECT_EQ(restored, state);
    o.num_workers = 3;
    Loader resumed(source(), o, restored);
    EXPECT_EQ(resumed.state(), state);
    const auto rest = take(resumed, 14 - k);
    for (size_t i = 0; i < rest.size(); ++i)
      expect_same(rest[i], all[static_cast<size_t>(k) + i],
                  "resumed at " + std::to_string(k) + ", batch " + std::to_string(i));
  }
}

TEST(Loader, ResumeRefusesAnotherConfiguration) {
  const auto o = small_options();
  const LoaderState good{11, 1, 2, 4, kFrames};
  EXPECT_NO_THROW(Loader(source(), o, good));
  auto bad = good;
  bad.seed = 5;
  EXPECT_EQ(error_of([&] { Loader(source(), o, bad); }),
            "loader: the resume state was saved with seed 5, this loader is configured with seed 11");
  bad = good;
  bad.batch_size = 8;
  EXPECT_EQ(error_of([&] { Loader(source(), o, bad); }),
            "loader: the resume state was saved with a global batch of 8, this loader's is 4 (batch_size 4 x "
            "world_size 1)");
  bad = good;
  bad.epoch_frames = 30;
  EXPECT_EQ(
      error_of([&] { Loader(source(), o, bad); }),
      "loader: the resume state was saved for 30 frames per epoch, this loader selects 25 (another dataset or split?)");
  bad = good;
  bad.batch_in_epoch = 6;
  EXPECT_EQ(error_of([&] { Loader(source(), o, bad); }),
            "loader: the resume state's batch 6 of epoch 1 is outside the epoch's 6 batches");
}

TEST(Loader, RanksShareEachGlobalBatch) {
  auto o = small_options();
  o.batch_size = 8;  // 25 frames: 3 global batches per epoch
  Loader single(source(), o);
  const auto global = take(single, 6);
  o.batch_size = 4;
  o.world_size = 2;
  std::vector<std::vector<Batch>> ranks;
  for (const int64_t rank : {0, 1}) {
    o.rank = rank;
    o.num_workers = static_cast<int>(rank) * 2;  // the worker count does not matter either
    Loader loader(source(), o);
    EXPECT_EQ(loader.batches_per_epoch(), 3);
    ranks.push_back(take(loader, 6));
  }
  for (size_t i = 0; i < global.size(); ++i) {
    SCOPED_TRACE("step " + std::to_string(i));
    const auto& a = ranks[0][i];
    const auto& b = ranks[1][i];
    EXPECT_TRUE(torch::equal(torch::cat({a.indices, b.indices}), global[i].indices));
    EXPECT_TRUE(torch::equal(torch::cat({a.images, b.images}), global[i].images));
    EXPECT_TRUE(torch::equal(torch::cat({a.actions, b.actions}), global[i].actions));
    EXPECT_EQ(a.epoch, global[i].epoch);
  }
  // The state is in global batches, so a run resumes on another device count.
  Loader first(source(), o);  // rank 1 of 2
  take(first, 2);
  o.batch_size = 8;
  o.world_size = 1;
  o.rank = 0;
  Loader resumed(source(), o, first.state());
  expect_same(*resumed.next(), global[2], "resumed on one device");
  EXPECT_EQ(error_of([&] {
              auto bad = o;
              bad.world_size = 2;
              bad.rank = 2;
              Loader(source(), bad);
            }),
            "loader: rank 2 is not in 0 .. world_size - 1 for world_size 2");
  EXPECT_EQ(error_of([&] {
              auto bad = o;
              bad.world_size = 2;
              bad.drop_last = false;
              Loader(source(), bad);
            }),
            "loader: world_size 2 needs drop_last = true");
}

TEST(LoaderState, JsonRoundTripAndErrors) {
  const LoaderState s{0xfedcba9876543210ULL, 3, 17, 32, 123456};
  const auto j = to_json(s);
  EXPECT_EQ(loader_state_from_json(nlohmann::json::parse(j.dump())), s);
  auto missing = j;
  missing.erase("epoch");
  EXPECT_EQ(error_of([&] { loader_state_from_json(missing); }), "loader state: missing field 'epoch'");
  auto negative = j;
  negative["batch_in_epoch"] = -1;
  EXPECT_EQ(error_of([&] { loader_state_from_json(negative); }),
            "loader state.batch_in_epoch: expected a non-negative integer, got -1");
  auto text = j;
  text["seed"] = "7";
  EXPECT_EQ(error_of([&] { loader_state_from_json(text); }),
            "loader state.seed: expected a non-negative integer, got \"7\"");
  // A checkpoint names its file: training_progress_from_json passes "FILE.loader".
  EXPECT_EQ(error_of([&] { loader_state_from_json(missing, "run/training_step.json.loader"); }),
            "run/training_step.json.loader: missing field 'epoch'");
  EXPECT_EQ(error_of([&] { loader_state_from_json(nlohmann::json::array()); }),
            "loader state: expected a JSON object, got array");
}

TEST(Loader, NormalisesPadsAndFlagsEpisodeEnds) {
  auto o = small_options();
  o.shuffle = false;
  o.drop_last = false;
  o.batch_size = kFrames;
  Loader loader(source(), o);
  EXPECT_EQ(loader.state_dim(), 3);
  EXPECT_EQ(loader.action_dim(), 2);
  const auto b = *loader.next();
  ASSERT_EQ(b.size(), kFrames);
  EXPECT_EQ(b.state.sizes(), (std::vector<int64_t>{kFrames, 5}));
  EXPECT_EQ(b.actions.sizes(), (std::vector<int64_t>{kFrames, 4, 4}));
  EXPECT_EQ(b.action_is_pad.sizes(), (std::vector<int64_t>{kFrames, 4}));
  EXPECT_EQ(b.state_dim, 3);
  EXPECT_EQ(b.action_dim, 2);
  const auto stats = quantile_stats();
  const std::vector<int64_t> lengths{5, 3, 7, 4, 6};
  int64_t i = 0;
  for (size_t e = 0; e < lengths.size(); ++e) {
    for (int64_t f = 0; f < lengths[e]; ++f, ++i) {
      SCOPED_TRACE("frame " + std::to_string(i));
      EXPECT_EQ(b.indices[i].item<int64_t>(), i);
      EXPECT_EQ(b.episode_indices[i].item<int64_t>(), static_cast<int64_t>(e));
      EXPECT_EQ(b.frame_indices[i].item<int64_t>(), f);
      EXPECT_EQ(b.tasks[static_cast<size_t>(i)], "task of episode " + std::to_string(e));
      // QUANTILES: 2 (x - q01) / (q99 - q01) - 1, then zeros up to max_state_dim.
      const auto& s = stats.at("observation.state");
      const auto want_state = (2 * (state_of(i).to(torch::kDouble) - s.q01) / (s.q99 - s.q01) - 1).to(torch::kFloat);
      EXPECT_TRUE(torch::allclose(b.state[i].slice(0, 0, 3), want_state, 1e-6, 1e-6)) << b.state[i];
      EXPECT_TRUE(torch::equal(b.state[i].slice(0, 3), torch::zeros({2})));
      const auto& a = stats.at("action");
      for (int64_t k = 0; k < 4; ++k) {
        // Past the episode end the last frame repeats and the pad flag is set.
        const bool past_end = f + k >= lengths[e];
        EXPECT_EQ(b.action_is_pad[i][k].item<bool>(), past_end) << "offset " << k;
        const int64_t source_frame = i - f + std::min(f + k, lengths[e] - 1);
        const auto want =
            (2 * (action_of(source_frame).to(torch::kDouble) - a.q01) / (a.q99 - a.q01) - 1).to(torch::kFloat);
        EXPECT_TRUE(torch::allclose(b.actions[i][k].slice(0, 0, 2), want, 1e-6, 1e-6)) << "offset " << k;
        EXPECT_TRUE(torch::equal(b.actions[i][k].slice(0, 2), torch::zeros({2})));
      }
    }
  }
}

TEST(Loader, OtherNormalisationModes) {
  auto o = small_options();
  o.shuffle = false;
  o.state_norm = NormMode::kMeanStd;
  o.action_norm = NormMode::kIdentity;
  o.stats.erase("action");  // IDENTITY needs no statistics
  Loader loader(source(), o);
  const auto b = *loader.next();  // frames 0..3
  const auto stats = quantile_stats();
  const auto& s = stats.at("observation.state");
  for (int64_t i = 0; i < 4; ++i) {
    const auto want = ((state_of(i).to(torch::kDouble) - s.mean) / (s.std + kNormEps)).to(torch::kFloat);
    EXPECT_TRUE(torch::allclose(b.state[i].slice(0, 0, 3), want, 1e-6, 1e-6));
    EXPECT_TRUE(torch::equal(b.actions[i][0].slice(0, 0, 2), action_of(i)));
  }
}

TEST(Loader, ImagesAndMasksFollowTheCameraSlots) {
  auto o = small_options();
  o.shuffle = false;
  o.cameras = {{"base_0_rgb", kFront},
               {"left_wrist_0_rgb", kWrist},
               {"right_wrist_0_rgb", ""},                           // configured empty
               {"top", "observation.images.not_in_this_dataset"}};  // absent from the dataset
  Loader loader(source(), o);
  EXPECT_EQ(loader.camera_names(),
            (std::vector<std::string>{"base_0_rgb", "left_wrist_0_rgb", "right_wrist_0_rgb", "top"}));
  const auto b = *loader.next();
  EXPECT_EQ(b.images.sizes(), (std::vector<int64_t>{4, 4, 3, 8, 8}));
  EXPECT_EQ(b.images.scalar_type(), torch::kFloat);
  EXPECT_TRUE(torch::equal(b.image_masks, torch::tensor({true, true, false, false}).expand({4, 4})));
  for (int64_t i = 0; i < 4; ++i) {
    const auto front = to_signed_unit(resize_with_pad(uint8_hwc_to_unit_chw(image_of(i, 0, 6, 8)), 8));
    const auto wrist = to_signed_unit(resize_with_pad(uint8_hwc_to_unit_chw(image_of(i, 1, 4, 4)), 8));
    // The loader uses the fused transform; it matches the LibTorch reference to float rounding.
    EXPECT_TRUE(torch::allclose(b.images[i][0], front, 0, 1e-5));
    EXPECT_TRUE(torch::allclose(b.images[i][1], wrist, 0, 1e-5));
    // The 6 x 8 front image is padded by one row above and below, which becomes -1.
    EXPECT_TRUE(torch::equal(b.images[i][0].select(1, 0), -torch::ones({3, 8})));
    EXPECT_TRUE(torch::equal(b.images[i][0].select(1, 7), -torch::ones({3, 8})));
    // The pixel values themselves: x / 255 * 2 - 1.
    EXPECT_NEAR(b.images[i][0][1][1][0].item<float>(), image_of(i, 0, 6, 8)[0][0][1].item<int>() / 255.0f * 2 - 1,
                1e-6);
    EXPECT_TRUE(torch::equal(b.images[i][2], -torch::ones({3, 8, 8})));
    EXPECT_TRUE(torch::equal(b.images[i][3], -torch::ones({3, 8, 8})));
  }
  EXPECT_GE(b.images.min().item<float>(), -1.0f);
  EXPECT_LE(b.images.max().item<float>(), 1.0f);
  // Default: every dataset camera, named by its key.
  Loader plain(source(), small_options());
  EXPECT_EQ(plain.camera_names(), (std::vector<std::string>{kFront, kWrist}));
  EXPECT_TRUE(plain.next()->image_masks.all().item<bool>());
}

TEST(Loader, ImageTransformIsSeededPerSampleNotPerThread) {
  std::mutex mu;
  std::map<std::pair<int64_t, int64_t>, uint64_t> seen;  // (epoch, index) -> sample seed
  auto o = small_options();
  o.image_transform = [&](const torch::Tensor& image, const ImageTransformContext& ctx) {
    {
      std::lock_guard lock(mu);
      seen[{ctx.epoch, ctx.index}] = ctx.sample_seed;
    }
    auto gen = at::detail::createCPUGenerator(derive_key({ctx.sample_seed, static_cast<uint64_t>(ctx.slot)}));
    EXPECT_GE(image.min().item<float>(), -1.0f);  // the transform sees the [-1, 1] image
    return (image + 0.1 * torch::rand(image.sizes(), gen)).clamp(-1, 1);
  };
  Loader inline_loader(source(), o);
  const auto expected = take(inline_loader, 8);
  o.num_workers = 3;
  {
    Loader threaded(source(), o);
    const auto got = take(threaded, 8);
    for (size_t i = 0; i < got.size(); ++i) expect_same(got[i], expected[i], "batch " + std::to_string(i));
  }  // joins the workers, which may still be prefetching, before `seen` is read
  for (const auto& [key, seed] : seen)
    EXPECT_EQ(seed, derive_key({11, static_cast<uint64_t>(RngStream::kAugment), static_cast<uint64_t>(key.first),
                                static_cast<uint64_t>(key.second)}));
  // The transform did something, and differently in the next epoch for the same frame.
  o.image_transform = nullptr;
  o.num_workers = 0;
  Loader untransformed(source(), o);
  const auto raw = take(untransformed, 8);
  EXPECT_FALSE(torch::equal(raw[0].images, expected[0].images));
  EXPECT_TRUE(torch::equal(raw[0].state, expected[0].state));
}

TEST(Loader, WorkersRunTheirOpsSingleThreaded) {
  if (at::get_parallel_info().find("OpenMP") == std::string::npos)
    GTEST_SKIP() << "LibTorch without OpenMP: workers share its one intra-op pool";
  const int before = at::get_num_threads();
  at::set_num_threads(2);
  std::mutex mu;
  std::set<int> threads_seen;
  auto o = small_options();
  o.image_transform = [&](const torch::Tensor& image, const ImageTransformContext&) {
    std::lock_guard lock(mu);
    threads_seen.insert(at::get_num_threads());
    return image;
  };
  o.num_workers = 2;
  { Loader(source(), o).next(); }
  EXPECT_EQ(threads_seen, (std::set<int>{1}));
  threads_seen.clear();
  o.num_workers = 0;  // in the caller's thread: the caller's setting
  { Loader(source(), o).next(); }
  EXPECT_EQ(threads_seen, (std::set<int>{2}));
  EXPECT_EQ(at::get_num_threads(), 2);  // the workers did not change the process-wide setting
  at::set_num_threads(before);
}

TEST(Loader, ErrorsSurfaceOnTheConsumerThread) {
  for (const int workers : {0, 3}) {
    SCOPED_TRACE(std::to_string(workers) + " workers");
    auto src = source();
    src->failing = {6, 5};  // both in the second batch; frame 5 fills the earlier slot
    auto o = small_options();
    o.shuffle = false;
    o.num_workers = workers;
    Loader loader(src, o);
    EXPECT_TRUE(loader.next().has_value());
    EXPECT_EQ(error_of([&] { loader.next(); }), "video memory.mp4: cannot decode frame 5 (corrupt packet)");
    // The loader stays failed, and destroying it does not hang.
    EXPECT_EQ(error_of([&] { loader.next(); }), "video memory.mp4: cannot decode frame 5 (corrupt packet)");
    EXPECT_EQ(loader.state().batch_in_epoch, 1);
  }
}

TEST(Loader, OpenpiAugmentationIsSeededPerImage) {
  AugmentOptions augment;
  augment.enabled = true;
  EXPECT_FALSE(openpi_augment_transform(AugmentOptions{}));  // disabled: no transform at all
  auto o = small_options();
  o.cameras = {{"base_0_rgb", kFront}, {"left_wrist_0_rgb", kWrist}, {"empty", ""}};
  Loader plain(source(), o);
  o.image_transform = openpi_augment_transform(augment);
  o.num_workers = 2;
  Loader augmented(source(), o);
  for (int step = 0; step < 7; ++step) {  // into the second epoch
    const auto raw = *plain.next();
    const auto got = *augmented.next();
    ASSERT_TRUE(torch::equal(raw.indices, got.indices));
    for (int64_t i = 0; i < raw.size(); ++i) {
      const auto index = static_cast<uint64_t>(raw.indices[i].item<int64_t>());
      for (int64_t c = 0; c < 2; ++c) {
        const auto seed = augment_seed(o.seed, static_cast<uint64_t>(raw.epoch), index, static_cast<uint64_t>(c));
        const auto want = augment_image(raw.images[i][c], seed, c == 1, augment);
        EXPECT_TRUE(torch::equal(got.images[i][c], want)) << "step " << step << " sample " << i << " camera " << c;
      }
      EXPECT_TRUE(torch::equal(got.images[i][2], -torch::ones({3, 8, 8})));  // empty slots stay -1
    }
    EXPECT_FALSE(torch::equal(raw.images, got.images));
  }
}

TEST(Loader, TransformErrorsNameTheFrame) {
  auto o = small_options();
  o.shuffle = false;
  o.num_workers = 2;
  o.image_transform = [](const torch::Tensor& image, const ImageTransformContext& ctx) {
    if (ctx.index == 2) throw std::runtime_error("augmentation failed");
    return ctx.index == 3 ? image.slice(1, 0, 4) : image;
  };
  Loader loader(source(), o);
  EXPECT_EQ(error_of([&] { loader.next(); }), "loader: frame 2: augmentation failed");
  o.image_transform = [](const torch::Tensor& image, const ImageTransformContext&) { return image.slice(1, 0, 4); };
  Loader shape(source(), o);
  EXPECT_EQ(error_of([&] { shape.next(); }),
            "loader: frame 0: the image transform for camera 'observation.images.front' returned [3, 4, 8], "
            "expected [3, 8, 8]");
}

TEST(Loader, StopsEarlyAndPrefetchesBoundedly) {
  auto src = source();
  auto o = small_options();
  o.num_workers = 4;
  o.prefetch_batches = 2;
  {
    Loader loader(src, o);
    EXPECT_TRUE(loader.next().has_value());
  }  // joins the workers with batches still queued
  // One probe, the consumed batch and at most prefetch_batches more.
  EXPECT_LE(src->calls.load(), 1 + (1 + o.prefetch_batches) * o.batch_size);
  { Loader unused(src, o); }  // never consumed
}

TEST(Loader, EpochsLimitEndsTheStream) {
  for (const int workers : {0, 2}) {
    auto o = small_options();
    o.epochs = 2;
    o.num_workers = workers;
    Loader loader(source(), o);
    EXPECT_EQ(take(loader, 12).size(), 12u);
    EXPECT_FALSE(loader.next().has_value());
    EXPECT_FALSE(loader.next().has_value());
    EXPECT_EQ(loader.state().epoch, 2);
  }
}

TEST(Loader, RejectsBadConfigurations) {
  auto with = [](const std::function<void(LoaderOptions&)>& edit) {
    auto o = small_options();
    edit(o);
    return error_of([&] { Loader(source(), o); });
  };
  EXPECT_EQ(with([](auto& o) { o.stats.erase("action"); }),
            "loader: QUANTILES normalisation of 'action' needs its statistics (meta/stats.json), and none were given");
  EXPECT_EQ(with([](auto& o) { o.stats["action"].q99 = torch::Tensor(); }),
            "normalisation of 'action': stats lack 'q99'");
  EXPECT_EQ(with([](auto& o) { o.stats["action"].q01 = torch::zeros({3}, torch::kDouble); }),
            "normalisation of 'action': stats 'q01' has 3 values, the feature has 2");
  EXPECT_EQ(with([](auto& o) { o.state_key = "observation.joints"; }),
            "loader: frame 0 has no feature 'observation.joints' (it has: action, observation.state)");
  EXPECT_EQ(with([](auto& o) { o.max_state_dim = 2; }),
            "loader: state 'observation.state' has 3 values, more than max_state_dim 2");
  EXPECT_EQ(with([](auto& o) { o.max_action_dim = 1; }),
            "loader: action 'action' has 2 values, more than max_action_dim 1");
  EXPECT_EQ(with([](auto& o) {
              o.cameras = {{"a", kFront}, {"a", kWrist}};
            }),
            "loader: camera slot 'a' is configured twice");
  EXPECT_EQ(with([](auto& o) { o.episodes = {2, 9}; }), "loader: episode 9 is not in the dataset");
  EXPECT_EQ(with([](auto& o) { o.episodes = {2, 2}; }), "loader: the episode list names an episode twice");
  EXPECT_EQ(with([](auto& o) { o.batch_size = 0; }), "loader: batch_size must be at least 1, got 0");
  EXPECT_EQ(with([](auto& o) { o.num_workers = -1; }), "loader: num_workers must be >= 0, got -1");
  EXPECT_EQ(with([](auto& o) { o.prefetch_batches = 0; }), "loader: prefetch_batches must be >= 1, got 0");
  EXPECT_EQ(error_of([] { Loader(nullptr, small_options()); }), "loader: no frame source");
  if (!torch::cuda::is_available()) {
    EXPECT_EQ(with([](auto& o) { o.pin_memory = true; }),
              "loader: pin_memory needs CUDA, and this LibTorch has no CUDA device (set pin_memory = false)");
  }
}

TEST(Loader, PinnedBatchesCopyToTheGpu) {
  if (!torch::cuda::is_available()) GTEST_SKIP() << "no CUDA device: pinned host memory needs one";
  auto o = small_options();
  o.pin_memory = true;
  o.num_workers = 2;
  Loader loader(source(), o);
  const auto b = *loader.next();
  EXPECT_TRUE(b.images.is_pinned());
  EXPECT_TRUE(b.actions.is_pinned());
  const auto gpu = b.to(torch::kCUDA, /*non_blocking=*/true);
  EXPECT_TRUE(gpu.images.is_cuda());
  expect_same(gpu.to(torch::kCPU), b, "round trip through the GPU");
}

TEST(Batch, MovesToADevice) {
  Loader loader(source(), small_options());
  const auto b = *loader.next();
  const auto c = b.to(torch::kCPU);
  expect_same(b, c, "cpu copy");
}

}  // namespace
}  // namespace fibertune
