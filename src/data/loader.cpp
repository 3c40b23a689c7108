#include "data/loader.h"

#include <ATen/Parallel.h>
#include <dlfcn.h>

#include <algorithm>
#include <condition_variable>
#include <exception>
#include <limits>
#include <mutex>
#include <numeric>
#include <set>
#include <thread>
#include <utility>

#include "core/error.h"
#include "core/log.h"
#include "data/delta_actions.h"
#include "data/image_transforms.h"
#include "data/sampler.h"
#include "data/split.h"

namespace fibertune {

// ---------------------------------------------------------------------------------------------
// openpi's augmentation as a transform

ImageTransform openpi_augment_transform(const AugmentOptions& options) {
  if (!options.enabled) return {};
  return [options](const torch::Tensor& image, const ImageTransformContext& c) {
    const bool wrist = is_wrist_camera(c.camera) || is_wrist_camera(c.key);
    const uint64_t seed = augment_seed(c.run_seed, static_cast<uint64_t>(c.epoch), static_cast<uint64_t>(c.index),
                                       static_cast<uint64_t>(c.slot));
    return augment_image(image, seed, wrist, options);
  };
}

// ---------------------------------------------------------------------------------------------
// Loader

namespace {

// Which batch goes where: the absolute batch number a = epoch * batches_per_epoch + batch.
struct Plan {
  int64_t epoch = 0;
  int64_t batch = 0;
  std::vector<int64_t> frames;  // global frame index per slot
};

// Worker threads each prepare whole samples, so intra-op parallelism inside them only multiplies
// threads (workers x an OpenMP team each) and competes with the training thread; PyTorch's
// DataLoader sets torch.set_num_threads(1) in its worker processes for the same reason. In one
// process at::set_num_threads is global, but OpenMP's thread count is per thread, and ATen's
// parallel_for asks omp_get_max_threads() of the calling thread. The symbol is looked up in the
// OpenMP runtime the process has loaded (the one LibTorch links, possibly a vendored copy); with
// LibTorch's native thread pool there is no such symbol and one pool is shared anyway.
void single_threaded_ops_in_this_thread() {
  using SetThreads = void (*)(int);
  static const auto set_threads = reinterpret_cast<SetThreads>(dlsym(RTLD_DEFAULT, "omp_set_num_threads"));
  if (set_threads == nullptr) return;
  at::get_num_threads();  // ATen's per-thread lazy initialisation first, or it would undo this
  set_threads(1);
}

const torch::Tensor& sample_feature(const FrameSample& sample, const std::string& key) {
  const auto it = sample.features.find(key);
  if (it == sample.features.end()) {
    std::string have;
    for (const auto& [k, v] : sample.features) have += (have.empty() ? "" : ", ") + k;
    fail("loader: frame ", sample.index, " has no feature '", key, "' (it has: ", have.empty() ? "none" : have, ")");
  }
  return it->second;
}

}  // namespace

class Loader::Impl {
 public:
  Impl(std::shared_ptr<const FrameSource> source, LoaderOptions options, std::optional<LoaderState> resume);
  ~Impl();

  std::optional<Batch> next();
  LoaderState state() const;

  int64_t batches_per_epoch() const { return batches_per_epoch_; }
  int64_t frames_per_epoch() const { return frames_per_epoch_; }
  const std::vector<std::string>& camera_names() const { return camera_names_; }
  int64_t state_dim() const { return state_dim_; }
  int64_t action_dim() const { return action_dim_; }

 private:
  // A batch being filled by the workers: slot i holds plan.frames[i] once done counts it.
  struct Pending {
    int64_t number = -1;  // absolute batch number, -1 while the entry is free
    Plan plan;
    Batch batch;
    int64_t done = 0;
    int64_t error_slot = std::numeric_limits<int64_t>::max();
    std::exception_ptr error;
  };

  void resolve_cameras();
  void probe_features(int64_t first_frame);
  Plan plan(int64_t number);  // under mu_ (the sampler caches)
  Batch allocate(const Plan& plan) const;
  // Reads and preprocesses frame `index` into slot `slot` of `batch`. Thread-safe: it reads only
  // what the constructor fixed and writes only that slot.
  void fill(Batch& batch, int64_t slot, int64_t index, int64_t epoch) const;
  void fill_or_throw_named(Batch& batch, int64_t slot, int64_t index, int64_t epoch) const;
  void worker();

  // Fixed at construction, read concurrently by the workers.
  std::shared_ptr<const FrameSource> source_;
  LoaderOptions options_;
  std::vector<std::string> camera_names_;
  std::vector<std::string> camera_keys_;  // per slot; empty for an empty slot
  std::vector<std::string> decode_keys_;  // distinct dataset cameras to decode
  DeltaIndices deltas_;
  std::string action_pad_key_;
  Normalizer normalizer_;
  int64_t state_dim_ = 0, action_dim_ = 0;
  int64_t batches_per_epoch_ = 0, frames_per_epoch_ = 0;
  int64_t end_ = 0;           // absolute batch number at which the stream ends
  int64_t global_batch_ = 0;  // batch_size x world_size: what the sampler cuts an epoch into

  // The order and the queue, under mu_.
  mutable std::mutex mu_;
  std::condition_variable work_cv_, done_cv_;
  std::unique_ptr<BatchSampler> sampler_;
  std::vector<Pending> ring_;  // prefetch_batches entries; batch a lives in ring_[a % size]
  int64_t consumed_ = 0;       // absolute number of the batch next() returns next
  int64_t work_number_ = 0;    // the next (batch, slot) a worker takes
  int64_t work_slot_ = 0;
  bool stop_ = false;
  std::exception_ptr failed_;
  std::vector<std::thread> workers_;
};

Loader::Impl::Impl(std::shared_ptr<const FrameSource> source, LoaderOptions options, std::optional<LoaderState> resume)
    : source_(std::move(source)), options_(std::move(options)) {
  check(source_ != nullptr, "loader: no frame source");
  const auto& o = options_;
  check(o.num_workers >= 0, "loader: num_workers must be >= 0, got ", o.num_workers);
  check(o.prefetch_batches >= 1, "loader: prefetch_batches must be >= 1, got ", o.prefetch_batches);
  check(o.batch_size >= 1, "loader: batch_size must be at least 1, got ", o.batch_size);
  check(o.world_size >= 1 && o.rank >= 0 && o.rank < o.world_size, "loader: rank ", o.rank,
        " is not in 0 .. world_size - 1 for world_size ", o.world_size);
  // Every rank must take the same number of full steps, so a partial last batch cannot be shared.
  check(o.world_size == 1 || o.drop_last, "loader: world_size ", o.world_size, " needs drop_last = true");
  global_batch_ = o.batch_size * o.world_size;
  check(o.epochs >= 0, "loader: epochs must be >= 0 (0: endless), got ", o.epochs);
  check(o.image_size >= 1, "loader: image_size must be positive, got ", o.image_size);
  check(o.action_horizon >= 1, "loader: action_horizon must be positive, got ", o.action_horizon);
  check(!o.pin_memory || torch::cuda::is_available(),
        "loader: pin_memory needs CUDA, and this LibTorch has no CUDA device (set pin_memory = false)");
  check(o.max_state_dim >= 1 && o.max_action_dim >= 1,
        "loader: max_state_dim and max_action_dim must be positive, got ", o.max_state_dim, " and ", o.max_action_dim);

  std::vector<int64_t> episodes = o.episodes;
  if (episodes.empty())
    for (const auto& e : source_->episodes()) episodes.push_back(e.episode_index);
  check(std::set<int64_t>(episodes.begin(), episodes.end()).size() == episodes.size(),
        "loader: the episode list names an episode twice");
  auto frames = episode_frames(source_->episodes(), episodes);
  const int64_t first_frame = frames.empty() ? -1 : frames.front();
  sampler_ = std::make_unique<BatchSampler>(std::move(frames),
                                            BatchSamplerOptions{global_batch_, o.seed, o.shuffle, o.drop_last});
  batches_per_epoch_ = sampler_->batches_per_epoch();
  frames_per_epoch_ = sampler_->num_frames();
  end_ = o.epochs > 0 ? o.epochs * batches_per_epoch_ : std::numeric_limits<int64_t>::max();

  if (resume) {
    const auto& r = *resume;
    check(r.seed == o.seed, "loader: the resume state was saved with seed ", r.seed,
          ", this loader is configured with seed ", o.seed);
    check(r.batch_size == global_batch_, "loader: the resume state was saved with a global batch of ", r.batch_size,
          ", this loader's is ", global_batch_, " (batch_size ", o.batch_size, " x world_size ", o.world_size, ")");
    check(r.epoch_frames == frames_per_epoch_, "loader: the resume state was saved for ", r.epoch_frames,
          " frames per epoch, this loader selects ", frames_per_epoch_, " (another dataset or split?)");
    check(r.epoch >= 0 && r.batch_in_epoch >= 0 && r.batch_in_epoch < batches_per_epoch_,
          "loader: the resume state's batch ", r.batch_in_epoch, " of epoch ", r.epoch, " is outside the epoch's ",
          batches_per_epoch_, " batches");
    consumed_ = r.epoch * batches_per_epoch_ + r.batch_in_epoch;
    work_number_ = consumed_;
  }

  resolve_cameras();
  probe_features(first_frame);

  ring_.resize(static_cast<size_t>(o.prefetch_batches));
  workers_.reserve(static_cast<size_t>(o.num_workers));
  for (int i = 0; i < o.num_workers; ++i) workers_.emplace_back([this] { worker(); });
}

Loader::Impl::~Impl() {
  {
    std::lock_guard lock(mu_);
    stop_ = true;
  }
  work_cv_.notify_all();
  for (auto& t : workers_) t.join();
}

void Loader::Impl::resolve_cameras() {
  const auto available = source_->camera_keys();
  std::vector<CameraSlot> slots = options_.cameras;
  if (slots.empty())
    for (const auto& key : available) slots.push_back({key, key});
  std::set<std::string> names, decode;
  for (const auto& slot : slots) {
    check(!slot.name.empty(), "loader: a camera slot has no name (dataset key '", slot.key, "')");
    check(names.insert(slot.name).second, "loader: camera slot '", slot.name, "' is configured twice");
    std::string key = slot.key;
    if (!key.empty() && std::find(available.begin(), available.end(), key) == available.end()) {
      std::string have;
      for (const auto& k : available) have += (have.empty() ? "" : ", ") + k;
      log_warn("loader: camera '", key, "' for slot '", slot.name,
               "' is not in the dataset (it has: ", have.empty() ? "none" : have,
               "); the slot is an empty image with mask false");
      key.clear();
    }
    if (!key.empty()) decode.insert(key);
    camera_names_.push_back(slot.name);
    camera_keys_.push_back(key);
  }
  decode_keys_.assign(decode.begin(), decode.end());
}

void Loader::Impl::probe_features(int64_t first_frame) {
  const auto& o = options_;
  std::vector<int64_t> offsets(static_cast<size_t>(o.action_horizon));
  std::iota(offsets.begin(), offsets.end(), int64_t{0});  // ref: pi05 action_delta_indices
  deltas_[o.action_key] = offsets;
  action_pad_key_ = o.action_key + "_is_pad";

  const FrameSample sample = source_->get(first_frame, deltas_, {});
  const auto& state = sample_feature(sample, o.state_key);
  check(state.dim() == 1, "loader: state '", o.state_key, "' must be a vector [D] per frame, got ", state.sizes());
  state_dim_ = state.size(0);
  const auto& action = sample_feature(sample, o.action_key);
  check(action.dim() == 2 && action.size(0) == o.action_horizon, "loader: action '", o.action_key, "' must come as [",
        o.action_horizon, ", D] for ", o.action_horizon, " delta indices, got ", action.sizes());
  action_dim_ = action.size(1);
  check(state_dim_ <= o.max_state_dim, "loader: state '", o.state_key, "' has ", state_dim_,
        " values, more than max_state_dim ", o.max_state_dim);
  check(action_dim_ <= o.max_action_dim, "loader: action '", o.action_key, "' has ", action_dim_,
        " values, more than max_action_dim ", o.max_action_dim);

  check_delta_dims(o.delta_action_dims, action_dim_, state_dim_, "data.delta_action_dims");
  const auto delta = to_delta_actions(action.to(torch::kFloat), state.to(torch::kFloat), o.delta_action_dims);
  for (const auto& [key, mode, probe] :
       {std::tuple{o.state_key, o.state_norm, state}, std::tuple{o.action_key, o.action_norm, delta}}) {
    const auto it = o.stats.find(key);
    check(mode == NormMode::kIdentity || it != o.stats.end(), "loader: ", norm_mode_name(mode), " normalisation of '",
          key, "' needs its statistics (meta/stats.json), and none were given");
    normalizer_.add(key, mode, it == o.stats.end() ? FeatureStats{} : it->second);
    // A stats entry lacking what the mode needs, or of another width, fails here, not in a worker.
    normalizer_.normalize(key, probe.to(torch::kFloat));
  }
}

Plan Loader::Impl::plan(int64_t number) {
  Plan p;
  p.epoch = number / batches_per_epoch_;
  p.batch = number % batches_per_epoch_;
  p.frames = sampler_->batch(p.epoch, p.batch);
  if (options_.world_size > 1) {  // this rank's contiguous share of the global batch
    const auto begin = p.frames.begin() + options_.rank * options_.batch_size;
    p.frames = std::vector<int64_t>(begin, begin + options_.batch_size);
  }
  return p;
}

Batch Loader::Impl::allocate(const Plan& plan) const {
  const auto& o = options_;
  const auto n = static_cast<int64_t>(plan.frames.size());
  const auto cams = static_cast<int64_t>(camera_names_.size());
  const auto host = torch::TensorOptions().pinned_memory(o.pin_memory);
  const auto f32 = host.dtype(torch::kFloat);
  const auto i64 = host.dtype(torch::kLong);
  const auto boolean = host.dtype(torch::kBool);
  Batch b;
  b.images = torch::empty({n, cams, 3, o.image_size, o.image_size}, f32);
  b.image_masks = torch::empty({n, cams}, boolean);
  b.camera_names = camera_names_;
  b.global_size = o.world_size > 1 ? global_batch_ : n;
  b.global_offset = o.world_size > 1 ? o.rank * o.batch_size : 0;
  b.tasks.resize(static_cast<size_t>(n));
  b.state = torch::empty({n, o.max_state_dim}, f32);
  b.actions = torch::empty({n, o.action_horizon, o.max_action_dim}, f32);
  b.action_is_pad = torch::empty({n, o.action_horizon}, boolean);
  b.indices = torch::empty({n}, i64);
  b.episode_indices = torch::empty({n}, i64);
  b.frame_indices = torch::empty({n}, i64);
  b.state_dim = state_dim_;
  b.action_dim = action_dim_;
  b.epoch = plan.epoch;
  b.batch_in_epoch = plan.batch;
  return b;
}

void Loader::Impl::fill(Batch& batch, int64_t slot, int64_t index, int64_t epoch) const {
  torch::NoGradGuard no_grad;
  const auto& o = options_;
  const FrameSample sample = source_->get(index, deltas_, decode_keys_);
  check(sample.index == index, "loader: the frame source returned frame ", sample.index, " for index ", index);

  // Cameras. ref: lerobot pi05 _preprocess_images (resize_with_pad, then x * 2 - 1); empty slots
  // are -1 with mask false. The fused transform writes straight into the batch.
  const auto images = batch.images[slot];
  bool* masks = batch.image_masks[slot].data_ptr<bool>();
  const uint64_t sample_seed = derive_key(
      {o.seed, static_cast<uint64_t>(RngStream::kAugment), static_cast<uint64_t>(epoch), static_cast<uint64_t>(index)});
  for (size_t c = 0; c < camera_keys_.size(); ++c) {
    auto dst = images[static_cast<int64_t>(c)];  // [3, S, S], contiguous
    const auto& key = camera_keys_[c];
    masks[c] = !key.empty();
    if (key.empty()) {
      dst.fill_(-1.0);
      continue;
    }
    const auto it = sample.cameras.find(key);
    check(it != sample.cameras.end(), "loader: frame ", index, ": the source returned no image for camera '", key, "'");
    check(it->second.dim() == 3 && it->second.size(2) == 3, "loader: frame ", index, ": camera '", key,
          "' must be [H, W, 3] RGB, got ", it->second.sizes());
    pi05_image_preprocess(it->second, o.image_size, dst);  // resize_with_pad, then x * 2 - 1
    if (!o.image_transform) continue;
    const ImageTransformContext context{camera_names_[c], key,        static_cast<int64_t>(c), index, epoch,
                                        o.seed,           sample_seed};
    const auto out = o.image_transform(dst, context);
    check(out.defined() && out.dim() == 3 && out.size(0) == 3 && out.size(1) == o.image_size &&
              out.size(2) == o.image_size,
          "loader: frame ", index, ": the image transform for camera '", camera_names_[c], "' returned ",
          out.defined() ? out.sizes() : c10::IntArrayRef{}, ", expected [3, ", o.image_size, ", ", o.image_size, "]");
    if (!out.is_same(dst)) dst.copy_(out);
  }

  // State [Ds] and actions [H, Da]: offsets where asked, normalise, then pad. ref: lerobot processor_pi05.py
  // (NormalizerProcessorStep before padding), openpi transforms.PadStatesAndActions.
  const auto& state = sample_feature(sample, o.state_key);
  check(state.dim() == 1 && state.size(0) == state_dim_, "loader: frame ", index, ": state '", o.state_key,
        "' has shape ", state.sizes(), ", expected [", state_dim_, "]");
  batch.state[slot].copy_(
      pad_last_dim(normalizer_.normalize(o.state_key, state.to(torch::kFloat)), o.max_state_dim, o.state_key));
  const auto& action = sample_feature(sample, o.action_key);
  check(action.dim() == 2 && action.size(0) == o.action_horizon && action.size(1) == action_dim_, "loader: frame ",
        index, ": action '", o.action_key, "' has shape ", action.sizes(), ", expected [", o.action_horizon, ", ",
        action_dim_, "]");
  const auto chunk = to_delta_actions(action.to(torch::kFloat), state.to(torch::kFloat), o.delta_action_dims);
  batch.actions[slot].copy_(pad_last_dim(normalizer_.normalize(o.action_key, chunk), o.max_action_dim, o.action_key));
  const auto pad = sample.is_pad.find(action_pad_key_);
  check(pad != sample.is_pad.end() && pad->second.numel() == o.action_horizon, "loader: frame ", index,
        ": the source returned no [", o.action_horizon, "] '", action_pad_key_, "' flags");
  batch.action_is_pad[slot].copy_(pad->second.reshape({-1}).to(torch::kBool));

  batch.indices.data_ptr<int64_t>()[slot] = index;
  batch.episode_indices.data_ptr<int64_t>()[slot] = sample.episode_index;
  batch.frame_indices.data_ptr<int64_t>()[slot] = sample.frame_index;
  batch.tasks[static_cast<size_t>(slot)] = sample.task;
}

void Loader::Impl::fill_or_throw_named(Batch& batch, int64_t slot, int64_t index, int64_t epoch) const {
  try {
    fill(batch, slot, index, epoch);
  } catch (const Error&) {
    throw;  // already one line naming the file or frame
  } catch (const c10::Error& e) {
    fail("loader: frame ", index, ": ", e.what_without_backtrace());
  } catch (const std::exception& e) {
    fail("loader: frame ", index, ": ", e.what());
  } catch (...) {
    fail("loader: frame ", index, ": unknown exception");
  }
}

void Loader::Impl::worker() {
  torch::NoGradGuard no_grad;
  single_threaded_ops_in_this_thread();
  const auto ring_size = static_cast<int64_t>(ring_.size());
  std::unique_lock lock(mu_);
  while (true) {
    work_cv_.wait(lock, [&] { return stop_ || (work_number_ < end_ && work_number_ < consumed_ + ring_size); });
    if (stop_) return;
    Pending& p = ring_[static_cast<size_t>(work_number_ % ring_size)];
    if (work_slot_ == 0) {
      p = Pending{};
      p.number = work_number_;
      try {
        p.plan = plan(work_number_);
        p.batch = allocate(p.plan);
      } catch (...) {  // e.g. out of memory: the batch fails as a whole
        p.error = std::current_exception();
        p.error_slot = 0;
        p.done = static_cast<int64_t>(p.plan.frames.size());
        ++work_number_;
        done_cv_.notify_all();
        continue;
      }
    }
    const int64_t slot = work_slot_;
    const auto n = static_cast<int64_t>(p.plan.frames.size());
    if (++work_slot_ == n) {
      ++work_number_;
      work_slot_ = 0;
    }
    lock.unlock();
    std::exception_ptr error;
    try {
      fill_or_throw_named(p.batch, slot, p.plan.frames[static_cast<size_t>(slot)], p.plan.epoch);
    } catch (...) {
      error = std::current_exception();
    }
    lock.lock();
    // Report the earliest failing slot, so the error does not depend on thread timing.
    if (error && slot < p.error_slot) {
      p.error = error;
      p.error_slot = slot;
    }
    if (++p.done == n) done_cv_.notify_all();
  }
}

std::optional<Batch> Loader::Impl::next() {
  if (failed_) std::rethrow_exception(failed_);
  if (workers_.empty()) {
    if (consumed_ >= end_) return std::nullopt;
    Plan p = plan(consumed_);
    Batch batch = allocate(p);
    try {
      for (size_t slot = 0; slot < p.frames.size(); ++slot)
        fill_or_throw_named(batch, static_cast<int64_t>(slot), p.frames[slot], p.epoch);
    } catch (...) {
      failed_ = std::current_exception();
      throw;
    }
    ++consumed_;
    return batch;
  }
  std::unique_lock lock(mu_);
  if (consumed_ >= end_) return std::nullopt;
  Pending& p = ring_[static_cast<size_t>(consumed_ % static_cast<int64_t>(ring_.size()))];
  done_cv_.wait(lock, [&] { return p.number == consumed_ && p.done == static_cast<int64_t>(p.plan.frames.size()); });
  if (p.error) {
    failed_ = p.error;
    std::rethrow_exception(failed_);
  }
  Batch batch = std::move(p.batch);
  p = Pending{};
  ++consumed_;
  lock.unlock();
  work_cv_.notify_all();
  return batch;
}

LoaderState Loader::Impl::state() const {
  std::lock_guard lock(mu_);
  return {options_.seed, consumed_ / batches_per_epoch_, consumed_ % batches_per_epoch_, global_batch_,
          frames_per_epoch_};
}

Loader::Loader(std::shared_ptr<const FrameSource> source, LoaderOptions options, std::optional<LoaderState> resume)
    : impl_(std::make_unique<Impl>(std::move(source), std::move(options), resume)) {}
Loader::~Loader() = default;
Loader::Loader(Loader&&) noexcept = default;
Loader& Loader::operator=(Loader&&) noexcept = default;

std::optional<Batch> Loader::next() { return impl_->next(); }
LoaderState Loader::state() const { return impl_->state(); }
int64_t Loader::batches_per_epoch() const { return impl_->batches_per_epoch(); }
int64_t Loader::frames_per_epoch() const { return impl_->frames_per_epoch(); }
const std::vector<std::string>& Loader::camera_names() const { return impl_->camera_names(); }
int64_t Loader::state_dim() const { return impl_->state_dim(); }
int64_t Loader::action_dim() const { return impl_->action_dim(); }

}  // namespace fibertune
