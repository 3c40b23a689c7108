// The training loader: FrameSource -> Batch, with decoding on worker threads, a bounded
// prefetch queue, a deterministic order and exact resumption.
//
// Order. Batch b of epoch e holds the frames at positions [b B, (b + 1) B) of a permutation of
// the selected frames drawn from (seed, e) (data/sampler.h; B the global batch, of which each
// data-parallel rank takes its share). That assignment is made before any worker touches the
// batch; workers only fill its slots, each sample by the same pure function of (source,
// options, epoch, frame), and next() returns batches strictly in order. So any number of
// workers, 0 included, yields bit-identical batches (on one machine: the image transform's SIMD
// path may round differently on another CPU), and two runs with one seed (the arms of a
// controlled comparison) see the same data in the same order.
//
// Resumption. state() is the position of the batch the next call to next() returns; a loader
// constructed with that state yields exactly the batches an uninterrupted run would have.
//
// Preprocessing (ref: lerobot policies/pi05, processor_pi05.py; reference notes 3.1-3.3): each
// camera slot is resized with padding to image_size and mapped to [-1, 1], then passed to the
// optional image transform (augmentation); state and actions are normalised with the dataset
// statistics, then zero-padded to max_state_dim / max_action_dim.
#pragma once

#include <nlohmann/json.hpp>

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "data/augment.h"
#include "data/camera_slot.h"
#include "data/frame_source.h"
#include "data/loader_state.h"
#include "data/normalize.h"
#include "data/stats.h"
#include "nn/batch.h"

namespace fibertune {

// What an image transform (augmentation) is told about the image it gets.
struct ImageTransformContext {
  std::string_view camera;  // the slot name
  std::string_view key;     // the dataset camera key filling the slot
  int64_t slot = 0;         // the slot position
  int64_t index = 0;        // the global frame index
  int64_t epoch = 0;
  uint64_t run_seed = 0;  // LoaderOptions::seed
  // derive_key({run_seed, kAugment, epoch, index}): one value per sample and epoch, whatever
  // the worker count. Seed a private generator from the context (this, or augment_seed(run_seed,
  // epoch, index, slot) of data/augment.h); never use LibTorch's global generator, whose state
  // depends on thread scheduling.
  uint64_t sample_seed = 0;
};

// Takes one preprocessed camera image, [3, S, S] float in [-1, 1] (after resize_with_pad and
// x * 2 - 1, as openpi's augmentation expects), and returns the transformed image, the same
// shape, in [-1, 1]; it may modify `image` in place and return it. Called concurrently from the
// worker threads: must be thread-safe. Never called for empty camera slots.
using ImageTransform = std::function<torch::Tensor(const torch::Tensor& image, const ImageTransformContext& context)>;

// openpi's training augmentation (data/augment.h) as a loader transform: each image draws from
// augment_seed(run_seed, epoch, index, slot), with the wrist treatment for slots whose name or
// dataset key contains "wrist". An empty transform when options.enabled is false.
ImageTransform openpi_augment_transform(const AugmentOptions& options);

struct LoaderOptions {
  // data.batch_size: samples per batch on this rank (LeRobot's default 8).
  int64_t batch_size = 8;
  // Data parallelism: the sampler cuts each epoch into global batches of batch_size x
  // world_size frames, and rank r takes the r-th batch_size of each. The global batches depend
  // only on their size, so runs on 1 x 32 and 4 x 8 devices see the same data. world_size > 1
  // needs drop_last. Set by the trainer from its process group.
  int64_t world_size = 1;
  int64_t rank = 0;
  // data.seed: seed of the frame order and of the image transform's seeds (LeRobot's 1000).
  uint64_t seed = 1000;
  // data.num_workers: threads that read, decode and preprocess samples; 0 does the work
  // inside next().
  int num_workers = 4;
  // data.prefetch_batches: batches prepared ahead of the consumer, at most; bounds memory to
  // about prefetch_batches + 1 batches.
  int prefetch_batches = 4;
  // data.shuffle: a fresh random order each epoch; false: ascending frame order.
  bool shuffle = true;
  // data.drop_last: drop each epoch's last partial batch, so every batch has batch_size
  // samples. LeRobot keeps it (drop_last=False); dropping keeps shapes fixed, and with shuffle
  // the dropped frames differ from epoch to epoch.
  bool drop_last = true;
  // data.pin_memory: allocate batches in page-locked host memory, so that
  // Batch::to(cuda, /*non_blocking=*/true) overlaps the copy with compute (LeRobot pins on CUDA).
  // Needs a CUDA build of LibTorch and a device.
  bool pin_memory = false;
  // data.epochs: stop after this many epochs (next() then returns nothing); 0: never stop.
  int64_t epochs = 0;
  // Episodes to draw from, e.g. one side of split_episodes (data/split.h); empty: all.
  std::vector<int64_t> episodes;
  // data.cameras: camera slots in the policy's order; empty: every dataset camera, named by its
  // key, in the dataset's order.
  std::vector<CameraSlot> cameras;
  // data.image_size: side of the square images the vision tower takes (pi0.5: 224).
  int64_t image_size = 224;
  // data.action_horizon: actions per sample, frames t .. t + horizon - 1 (pi0.5's chunk_size 50).
  int64_t action_horizon = 50;
  // data.state_key / data.action_key: dataset keys of the state and action vectors.
  std::string state_key = "observation.state";
  std::string action_key = "action";
  // data.max_state_dim / data.max_action_dim: widths the policy takes; shorter vectors are
  // zero-padded after normalisation (pi0.5: 32).
  int64_t max_state_dim = 32;
  int64_t max_action_dim = 32;
  // data.state_norm / data.action_norm: IDENTITY, MEAN_STD, MIN_MAX or QUANTILES (LeRobot's
  // pi0.5 default: QUANTILES for both).
  NormMode state_norm = NormMode::kQuantiles;
  NormMode action_norm = NormMode::kQuantiles;
  // data.delta_action_dims: action dimensions given as offsets from the frame's state
  // (data/delta_actions.h), before normalisation; `stats` must then hold the offsets'
  // statistics under action_key (delta_action_stats). Empty: absolute actions.
  std::vector<int64_t> delta_action_dims;
  // Statistics by feature key, e.g. read_stats_json(meta/stats.json) or LeRobotDataset::stats().
  StatsTable stats;
  // Optional per-sample image transform, e.g. openpi_augment_transform(data.augment); none by
  // default.
  ImageTransform image_transform;
};

// One consumer thread calls next() and state(); the workers are internal.
class Loader {
 public:
  // Validates the options against the source (it reads one sample, without cameras, to learn
  // the state and action widths) and starts the workers. With `resume`, starts at its position.
  // Throws fibertune::Error on an invalid option, a state or action key the source lacks, a
  // width above the policy's, missing statistics for a normalised feature, an unknown episode,
  // pin_memory without CUDA, or a resume state whose seed, global batch or epoch size differs
  // from this loader's.
  Loader(std::shared_ptr<const FrameSource> source, LoaderOptions options,
         std::optional<LoaderState> resume = std::nullopt);
  // Stops and joins the workers; a consumer may stop at any point.
  ~Loader();
  Loader(Loader&&) noexcept;
  Loader& operator=(Loader&&) noexcept;

  // The next batch, or nothing once `epochs` epochs are done. A failure reading or processing
  // any of its samples (a corrupt video frame, a bad shape) is rethrown here, on the calling
  // thread, as the fibertune::Error the source raised (other exceptions become one naming the
  // frame); when several samples fail, the one earliest in the batch is reported. A loader
  // whose batch failed keeps rethrowing that error.
  std::optional<Batch> next();

  // The position of the batch next() returns next.
  LoaderState state() const;
  int64_t batches_per_epoch() const;
  int64_t frames_per_epoch() const;  // the selected frames
  const std::vector<std::string>& camera_names() const;
  int64_t state_dim() const;
  int64_t action_dim() const;

 private:
  class Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace fibertune
