#include "eval/features.h"

#include <ATen/CPUGeneratorImpl.h>

#include <algorithm>
#include <optional>
#include <sstream>

#include "core/error.h"
#include "core/rng.h"
#include "data/lerobot/dataset.h"
#include "data/loader.h"
#include "nn/device.h"
#include "objective/token_pairing.h"
#include "train/checkpoint.h"
#include "train/policy_source.h"

namespace fibertune::eval {
namespace {

// The first of `colors` that is a whole word of `task`, or -1.
int64_t color_of(const std::string& task, const std::vector<std::string>& colors) {
  std::istringstream words(task);
  std::string word;
  while (words >> word) {
    word.erase(std::remove_if(word.begin(), word.end(), [](char c) { return c == ',' || c == '.'; }), word.end());
    const auto it = std::find(colors.begin(), colors.end(), word);
    if (it != colors.end()) return it - colors.begin();
  }
  return -1;
}

// The loader the run trained with, reading every frame of `episodes` once, in order.
LoaderOptions loader_for(const PolicyProcessor& p, const PolicyModel& policy, const FeatureOptions& o) {
  LoaderOptions l = loader_options_for(p, policy.horizon(), policy.max_state_dim(), policy.max_action_dim());
  l.batch_size = o.batch_size;
  l.num_workers = 2;
  l.shuffle = false;
  l.drop_last = false;
  l.epochs = 1;
  l.episodes = o.episodes;
  return l;
}

// The rows `keep` of a batch (every per-sample tensor and the tasks).
Batch rows_of(const Batch& batch, const std::vector<int64_t>& keep) {
  const auto rows = torch::tensor(keep, torch::kLong);
  Batch b = batch;
  for (auto* t : {&b.images, &b.image_masks, &b.state, &b.actions, &b.action_is_pad, &b.indices, &b.episode_indices,
                  &b.frame_indices})
    *t = t->index_select(0, rows);
  b.tasks.clear();
  for (const int64_t i : keep) b.tasks.push_back(batch.tasks[static_cast<size_t>(i)]);
  return b;
}

}  // namespace

FeatureSet extract_features(const std::filesystem::path& checkpoint, const std::filesystem::path& dataset,
                            const FeatureOptions& options) {
  check(options.max_frames >= 2, "diagnose: --max-frames must be >= 2, got ", options.max_frames);
  torch::NoGradGuard no_grad;
  // A LeRobot policy folder is normalised with the statistics of the dataset it is diagnosed on.
  const auto stats = is_lerobot_policy_folder(checkpoint) ? dataset / "meta" / "stats.json" : std::filesystem::path{};
  const CheckpointRead read = read_policy(checkpoint, {stats, {}});
  PolicyOptions po = read.processor.policy;
  po.pretrained = read.pretrained_model;
  auto policy = make_policy(po);
  policy->module().eval();
  PolicyHook hook = options.hook;
  hook.enabled = true;
  const int64_t hook_tokens = policy->hook_shape(hook).first;
  auto teacher = make_teacher(options.teacher, policy->image_size());
  const torch::Device device = parse_device(options.device, "diagnose --device");
  if (!device.is_cpu()) {
    policy->to(device);
    teacher->to(device);
  }

  std::shared_ptr<const LeRobotDataset> source = LeRobotDataset::open(dataset);
  Loader loader(source, loader_for(read.processor, *policy, options));
  const int64_t stride =
      std::max<int64_t>(1, (loader.frames_per_epoch() + options.max_frames - 1) / options.max_frames);

  std::vector<torch::Tensor> tokens, teacher_tokens, actions, frames;
  std::vector<int64_t> colors;
  int64_t seen = 0, batch_index = 0;
  while (auto batch = loader.next()) {
    // Every stride-th frame of the ordered stream: episodes keep their share of the frames.
    std::vector<int64_t> keep;
    for (int64_t i = 0; i < batch->size(); ++i, ++seen)
      if (seen % stride == 0) keep.push_back(i);
    if (keep.empty()) continue;
    Batch b = rows_of(*batch, keep).to(device);
    for (const auto& task : b.tasks) colors.push_back(color_of(task, options.colors));
    if (!options.prompt.empty()) std::fill(b.tasks.begin(), b.tasks.end(), options.prompt);
    // The flow noise only enters the task loss, not the hooked tokens; fixed for repeatability.
    auto generator =
        at::make_generator<at::CPUGeneratorImpl>(derive_key({0x6469616775ull, static_cast<uint64_t>(batch_index++)}));
    const auto out = policy->forward_train(b, hook, generator);
    tokens.push_back(out.hooked.to(torch::kCPU, torch::kFloat));
    const auto z = teacher->encode(b.images.select(1, hook.camera));
    teacher_tokens.push_back(pair_teacher_tokens(z, hook_tokens).to(torch::kCPU, torch::kFloat));
    actions.push_back(b.actions.select(1, 0).narrow(-1, 0, b.action_dim).to(torch::kCPU, torch::kFloat));
    frames.push_back(b.indices.to(torch::kCPU));
  }
  check(!tokens.empty(), "diagnose: ", dataset.string(), ": the selected episodes hold no frames");
  FeatureSet f;
  f.tokens = torch::cat(tokens);
  f.teacher = torch::cat(teacher_tokens);
  f.actions = torch::cat(actions);
  f.frames = torch::cat(frames);
  f.colors = torch::tensor(colors, torch::kLong);
  f.color_names = options.colors;
  return f;
}

}  // namespace fibertune::eval
