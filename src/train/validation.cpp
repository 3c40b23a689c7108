#include "train/validation.h"

#include <ATen/CPUGeneratorImpl.h>

#include <utility>

#include "core/error.h"
#include "core/rng.h"
#include "data/frame_source.h"
#include "models/policy.h"
#include "models/teacher.h"
#include "objective/token_pairing.h"

namespace fibertune {

ValidationSet::ValidationSet(std::shared_ptr<const FrameSource> source, LoaderOptions options, int64_t batches,
                             const torch::Device& device) {
  check(batches >= 1, "train.val_batches must be >= 1, got ", batches);
  // One pass in a fixed shuffled order on this thread: the set is the first `batches` batches.
  options.world_size = 1;
  options.rank = 0;
  options.num_workers = 0;
  options.epochs = 1;
  options.drop_last = true;
  options.image_transform = nullptr;  // validation sees what evaluation sees
  Loader loader(std::move(source), options);
  check(loader.batches_per_epoch() >= 1, "train.val_every: the validation episodes hold ", loader.frames_per_epoch(),
        " frames, fewer than one batch of ", options.batch_size, " (raise data.val_fraction)");
  while (static_cast<int64_t>(batches_.size()) < batches) {
    auto next = loader.next();
    if (!next) break;
    batches_.push_back(next->to(device));
  }
}

double ValidationSet::task_loss(PolicyModel& policy, uint64_t seed) const {
  torch::NoGradGuard no_grad;
  double sum = 0;
  for (size_t i = 0; i < batches_.size(); ++i) {
    auto generator =
        at::make_generator<at::CPUGeneratorImpl>(derive_key({seed, static_cast<uint64_t>(RngStream::kValidation), i}));
    sum += policy.forward_train(batches_[i], PolicyHook{.enabled = false}, generator).task_loss.item<double>();
  }
  return sum / static_cast<double>(batches_.size());
}

Diagnostics ValidationSet::diagnostics(PolicyModel& policy, Teacher& teacher, PolicyHook hook, uint64_t seed) const {
  torch::NoGradGuard no_grad;
  hook.enabled = true;
  std::vector<torch::Tensor> tokens, teacher_tokens, actions, indices;
  for (size_t i = 0; i < batches_.size(); ++i) {
    const Batch& b = batches_[i];
    auto generator =
        at::make_generator<at::CPUGeneratorImpl>(derive_key({seed, static_cast<uint64_t>(RngStream::kValidation), i}));
    const auto out = policy.forward_train(b, hook, generator);
    tokens.push_back(out.hooked.to(torch::kCPU, torch::kFloat));     // [B, T, d]
    const auto z = teacher.encode(b.images.select(1, hook.camera));  // [B, T_t, d_t]
    teacher_tokens.push_back(pair_teacher_tokens(z, out.hooked.size(1)).to(torch::kCPU, torch::kFloat));
    actions.push_back(b.actions.select(1, 0).narrow(-1, 0, b.action_dim).to(torch::kCPU, torch::kFloat));  // [B, k]
    indices.push_back(b.indices.to(torch::kCPU));
  }
  const auto order = torch::argsort(torch::cat(indices));
  return compute_diagnostics(torch::cat(tokens).index_select(0, order),
                             torch::cat(teacher_tokens).index_select(0, order),
                             torch::cat(actions).index_select(0, order));
}

}  // namespace fibertune
