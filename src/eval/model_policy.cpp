#include "eval/model_policy.h"

#include <ATen/CPUGeneratorImpl.h>

#include <optional>
#include <utility>

#include "core/error.h"
#include "core/log.h"
#include "core/rng.h"
#include "data/delta_actions.h"
#include "data/image_transforms.h"
#include "data/normalize.h"
#include "nn/device.h"
#include "train/policy_source.h"

namespace fibertune::eval {
namespace {

// A stream identifier of its own, so the sampling noise is unrelated to the loader's order,
// split and augmentation streams (core/rng.h RngStream 1..3) under the same seed.
constexpr uint64_t kSampleStream = 0x65766121;  // "eva!"

std::string image_names(const eval::Observation& obs) {
  std::string names;
  for (const auto& [name, image] : obs.images) names += (names.empty() ? "" : ", ") + name;
  return names.empty() ? "none (was rendering off?)" : names;
}

// One batch of the samples of `parts` (one-sample batches of the same policy), in order.
Batch concatenate(const std::vector<Batch>& parts) {
  Batch out = parts.front();
  out.tasks.clear();
  const auto cat = [&](torch::Tensor Batch::*field) {
    std::vector<torch::Tensor> t;
    for (const auto& p : parts) t.push_back(p.*field);
    out.*field = torch::cat(t);
  };
  for (auto field : {&Batch::images, &Batch::image_masks, &Batch::state, &Batch::actions, &Batch::action_is_pad,
                     &Batch::indices, &Batch::episode_indices, &Batch::frame_indices})
    cat(field);
  for (const auto& p : parts) out.tasks.insert(out.tasks.end(), p.tasks.begin(), p.tasks.end());
  return out;
}

}  // namespace

std::string observation_camera_name(const std::string& dataset_key) {
  if (dataset_key.starts_with(kImageKeyPrefix)) return dataset_key.substr(kImageKeyPrefix.size());
  return dataset_key;
}

uint64_t sample_seed(uint64_t episode_seed, int64_t call) {
  return derive_key({episode_seed, kSampleStream, static_cast<uint64_t>(call)});
}

Batch observation_batch(const eval::Observation& obs, const PolicyProcessor& processor, const BatchShape& shape) {
  torch::NoGradGuard no_grad;
  const auto& p = processor;
  check(p.image_size >= 1, "eval: the checkpoint's processor has image_size ", p.image_size,
        ", expected a positive size");
  const auto cams = static_cast<int64_t>(p.cameras.size());
  check(cams >= 1, "eval: the checkpoint's processor lists no camera slots");
  const auto f32 = torch::TensorOptions().dtype(torch::kFloat);

  Batch b;
  // Cameras. ref: data/loader.cpp Loader::Impl::fill (the same kernel, written into the slot).
  b.images = torch::empty({1, cams, 3, p.image_size, p.image_size}, f32);
  b.image_masks = torch::empty({1, cams}, torch::kBool);
  bool* masks = b.image_masks.data_ptr<bool>();
  int64_t filled = 0;
  for (int64_t c = 0; c < cams; ++c) {
    const auto& slot = p.cameras[static_cast<size_t>(c)];
    b.camera_names.push_back(slot.name);
    auto dst = b.images[0][c];  // [3, S, S], contiguous
    const std::string camera = observation_camera_name(slot.key);
    const auto it = camera.empty() ? obs.images.end() : obs.images.find(camera);
    masks[c] = it != obs.images.end();
    if (!masks[c]) {
      dst.fill_(-1.0);
      continue;
    }
    const eval::Image& image = it->second;
    check(image.width >= 1 && image.height >= 1 &&
              image.rgb.size() == static_cast<size_t>(image.width) * static_cast<size_t>(image.height) * 3,
          "eval: observation image '", camera, "' has ", image.rgb.size(), " bytes for ", image.width, " x ",
          image.height, " RGB (expected width * height * 3)");
    const auto pixels =
        torch::from_blob(const_cast<uint8_t*>(image.rgb.data()), {image.height, image.width, 3}, torch::kByte);
    pi05_image_preprocess(pixels, p.image_size, dst);  // resize_with_pad, then x * 2 - 1, as the loader
    ++filled;
  }
  if (filled == 0) {
    std::string keys;
    for (const auto& slot : p.cameras) keys += (keys.empty() ? "" : ", ") + (slot.key.empty() ? "(empty)" : slot.key);
    fail("eval: no observation image matches any camera of the checkpoint (it expects ", keys, "; the observation has ",
         image_names(obs), ")");
  }

  // State: normalise, then pad. ref: data/loader.cpp (NormalizerProcessorStep before padding).
  check(static_cast<int64_t>(obs.state.size()) == p.state_dim, "eval: the observation state has ", obs.state.size(),
        " values, the checkpoint's '", p.state_key, "' has ", p.state_dim);
  check(p.state_dim <= shape.max_state_dim, "eval: the checkpoint's state width ", p.state_dim,
        " exceeds the policy's max_state_dim ", shape.max_state_dim);
  const auto state = torch::from_blob(const_cast<float*>(obs.state.data()), {p.state_dim}, f32);
  b.state = pad_last_dim(normalize(state, p.state_stats, p.state_norm, p.state_key), shape.max_state_dim, p.state_key)
                .reshape({1, shape.max_state_dim})
                .contiguous();

  b.tasks = {obs.task};
  b.actions = torch::zeros({1, shape.horizon, shape.max_action_dim}, f32);
  b.action_is_pad = torch::zeros({1, shape.horizon}, torch::kBool);
  b.indices = torch::full({1}, obs.step, torch::kLong);
  b.episode_indices = torch::zeros({1}, torch::kLong);
  b.frame_indices = torch::full({1}, obs.step, torch::kLong);
  b.state_dim = p.state_dim;
  b.action_dim = p.action_dim;
  return b;
}

ModelPolicy::ModelPolicy(const std::filesystem::path& path, const ModelPolicyOptions& options)
    : device_(parse_device(options.device, "eval --device")) {
  const CheckpointRead read = read_policy(path, {options.stats, options.tokenizer});
  dir_ = read.dir;
  processor_ = read.processor;
  PolicyOptions po = processor_.policy;
  po.pretrained = read.pretrained_model;
  if (!options.dtype.empty()) {
    check(options.dtype == "float32" || options.dtype == "bfloat16", "eval: unknown dtype '", options.dtype,
          "' (expected float32 or bfloat16)");
    po.dtype = options.dtype;
  }
  policy_ = make_policy(po);
  check(policy_ != nullptr, "eval: no policy was built for ", dir_.string());

  const auto& p = processor_;
  check(p.image_size == policy_->image_size(), "eval: ", dir_.string(), ": the processor's image_size ", p.image_size,
        " differs from the policy's ", policy_->image_size());
  check(static_cast<int64_t>(p.cameras.size()) <= policy_->max_cameras(), "eval: ", dir_.string(),
        ": the processor has ", p.cameras.size(), " camera slots, the policy takes at most ", policy_->max_cameras());
  check(p.action_dim >= 1 && p.action_dim <= policy_->max_action_dim(), "eval: ", dir_.string(),
        ": the processor's action_dim ", p.action_dim, " is not in 1 .. ", policy_->max_action_dim());
  check(p.state_dim >= 1 && p.state_dim <= policy_->max_state_dim(), "eval: ", dir_.string(),
        ": the processor's state_dim ", p.state_dim, " is not in 1 .. ", policy_->max_state_dim());
  shape_ = {policy_->max_state_dim(), policy_->max_action_dim(), policy_->horizon()};
  // A statistics entry that does not fit fails here rather than in the first episode.
  normalize(torch::zeros({p.state_dim}), p.state_stats, p.state_norm, p.state_key);
  unnormalize(torch::zeros({p.action_dim}), p.action_stats, p.action_norm, p.action_key);
  if (!device_.is_cpu()) policy_->to(device_);
}

ModelPolicy::~ModelPolicy() = default;

void ModelPolicy::reset(uint64_t episode_seed) {
  episode_seed_ = episode_seed;
  calls_ = 0;
}

Batch ModelPolicy::make_batch(const eval::Observation& obs) const { return observation_batch(obs, processor_, shape_); }

torch::Tensor ModelPolicy::sample_actions(const eval::Observation& obs) {
  if (!warned_missing_) {
    // A camera the policy was trained with but the observation lacks changes its input
    // distribution; say so once rather than on every query.
    warned_missing_ = true;
    for (const auto& slot : processor_.cameras)
      if (!slot.key.empty() && !obs.images.contains(observation_camera_name(slot.key)))
        log_warn("eval: camera slot '", slot.name, "' (", slot.key, ") has no observation image '",
                 observation_camera_name(slot.key), "'; it is an empty slot (the observation has ", image_names(obs),
                 ")");
  }
  return sample_batch({&obs}, sample_seed(episode_seed_, calls_++))[0];
}

torch::Tensor ModelPolicy::sample_batch(const std::vector<const eval::Observation*>& observations, uint64_t seed) {
  torch::NoGradGuard no_grad;
  check(!observations.empty(), "eval: sample_batch needs at least one observation");
  Batch batch = make_batch(*observations[0]);
  if (observations.size() > 1) {
    std::vector<Batch> parts = {std::move(batch)};
    for (size_t i = 1; i < observations.size(); ++i) parts.push_back(make_batch(*observations[i]));
    batch = concatenate(parts);
  }
  const auto b = static_cast<int64_t>(observations.size());
  if (!device_.is_cpu()) batch = batch.to(device_);
  auto generator = at::make_generator<at::CPUGeneratorImpl>(seed);
  const torch::Tensor chunk = policy_->sample_actions(batch, generator);
  check(chunk.dim() == 3 && chunk.size(0) == b && chunk.size(2) >= processor_.action_dim, "eval: policy ",
        policy_->config_name(), " returned actions of shape ", chunk.sizes(), ", expected [", b,
        ", H, >= ", processor_.action_dim, "]");
  const auto actions = chunk.slice(2, 0, processor_.action_dim).to(torch::kCPU, torch::kFloat);
  const auto raw = unnormalize(actions, processor_.action_stats, processor_.action_norm, processor_.action_key);
  // Offsets back to targets, from the state each chunk was asked for. ref: openpi AbsoluteActions.
  std::vector<torch::Tensor> states;
  for (const auto* obs : observations)
    states.push_back(torch::from_blob(const_cast<float*>(obs->state.data()), {processor_.state_dim}, torch::kFloat));
  return to_absolute_actions(raw, torch::stack(states), processor_.delta_action_dims).contiguous();
}

}  // namespace fibertune::eval
