#include "pretrain/teacher_pretrain.h"

#include <ATen/CPUGeneratorImpl.h>

#include <cmath>
#include <numbers>

#include "core/error.h"
#include "diagnostics/cross_fit.h"
#include "models/seeded_init.h"
#include "nn/tensor_file.h"
#include "sim/pickplace_env.h"

namespace fibertune::pretrain {
namespace {

constexpr int64_t kEvalBatch = 256;

// The trainable heads (paper-free scaffolding, dropped after pretraining).
struct Heads : torch::nn::Module {
  Heads(int64_t width, int64_t classes)
      : scene(register_module("scene", torch::nn::Linear(width, classes))),
        presence(register_module("presence", torch::nn::Linear(width, classes))) {}
  torch::nn::Linear scene, presence;
};

double learning_rate(const TeacherPretrainOptions& o, int64_t step) {
  if (step < o.warmup_steps) return o.lr * static_cast<double>(step + 1) / static_cast<double>(o.warmup_steps);
  const double t =
      static_cast<double>(step - o.warmup_steps) / static_cast<double>(std::max<int64_t>(1, o.steps - o.warmup_steps));
  const double cosine = 0.5 * (1 + std::cos(std::numbers::pi * std::min(1.0, t)));
  return o.lr * (o.final_lr_fraction + (1 - o.final_lr_fraction) * cosine);
}

// labels [B, T, C] -> loss of the two heads on features [B, T, D].
torch::Tensor heads_loss(Heads& heads, const torch::Tensor& features, const torch::Tensor& labels) {
  const auto scene = -(labels * torch::log_softmax(heads.scene(features), -1)).sum(-1).mean();
  const auto present = (labels > 0).to(torch::kFloat32);
  const auto presence = torch::binary_cross_entropy_with_logits(heads.presence(features), present);
  return scene + presence;
}

// Contiguous fold f of n rows: [begin, end).
std::pair<int64_t, int64_t> fold_range(int64_t n, int64_t folds, int64_t f) {
  return {n * f / folds, n * (f + 1) / folds};
}

// Cross-fit ridge regression of targets [N, k] from features [N, d] (both centred on each
// fold's training rows); the held-out predictions [N, k].
torch::Tensor cross_fit_regression(const torch::Tensor& features, const torch::Tensor& targets, int64_t folds) {
  const int64_t n = features.size(0);
  auto predicted = torch::empty_like(targets, torch::kFloat64);
  for (int64_t f = 0; f < folds; ++f) {
    const auto [b, e] = fold_range(n, folds, f);
    const auto train_x = torch::cat({features.slice(0, 0, b), features.slice(0, e, n)});
    const auto train_y = torch::cat({targets.slice(0, 0, b), targets.slice(0, e, n)});
    const auto mx = train_x.mean(0, true), my = train_y.mean(0, true);
    const auto w = fit_ridge_probe(train_x - mx, train_y - my, 1e-3);  // [k, d]
    predicted.slice(0, b, e).copy_(torch::matmul(features.slice(0, b, e) - mx, w.t()) + my);
  }
  return predicted;
}

}  // namespace

Radio initial_teacher(const std::string& architecture, uint64_t seed) {
  SeededDefaultGenerator seeded(seed);
  return Radio(radio_options(architecture));
}

torch::Tensor teacher_features(Radio& teacher, const torch::Tensor& images) {
  std::vector<torch::Tensor> out;
  for (int64_t b = 0; b < images.size(0); b += kEvalBatch)
    out.push_back(teacher->encode((images.slice(0, b, b + kEvalBatch) + 1) / 2));
  return torch::cat(out);
}

PretrainedTeacher pretrain_teacher(const SceneSet& train, const SceneSet& held_out, const TeacherPretrainOptions& o) {
  check(train.size() >= o.batch_size, "teacher pretraining: ", train.size(), " scenes for a batch of ", o.batch_size);
  check(o.steps >= 1 && o.log_every >= 1, "teacher pretraining: steps and log_every must be >= 1");
  Radio teacher = initial_teacher(o.architecture, o.init_seed);
  std::shared_ptr<Heads> heads;
  {
    SeededDefaultGenerator seeded(o.init_seed + 1);
    heads = std::make_shared<Heads>(teacher->dim(), train.num_classes);
  }
  std::vector<torch::Tensor> params;
  for (auto& p : teacher->parameters()) {
    p.set_requires_grad(true);
    params.push_back(p);
  }
  for (auto& p : heads->parameters()) params.push_back(p);
  torch::optim::AdamW optimizer(params, torch::optim::AdamWOptions(o.lr).weight_decay(o.weight_decay));

  auto order = at::detail::createCPUGenerator(o.order_seed);
  torch::Tensor perm;
  int64_t cursor = train.size();
  double window = 0;
  PretrainedTeacher result;
  for (int64_t step = 0; step < o.steps; ++step) {
    if (cursor + o.batch_size > train.size()) {  // a fresh epoch order
      perm = torch::randperm(train.size(), order, torch::kInt64);
      cursor = 0;
    }
    const auto idx = perm.slice(0, cursor, cursor + o.batch_size);
    cursor += o.batch_size;
    for (auto& group : optimizer.param_groups())
      static_cast<torch::optim::AdamWOptions&>(group.options()).lr(learning_rate(o, step));
    const auto features = teacher->features((train.images.index_select(0, idx) + 1) / 2);
    const auto loss = heads_loss(*heads, features, train.labels.index_select(0, idx));
    optimizer.zero_grad();
    loss.backward();
    optimizer.step();
    window += loss.item<double>();
    if ((step + 1) % o.log_every == 0 || step + 1 == o.steps) {
      const int64_t span = (step + 1) % o.log_every == 0 ? o.log_every : (step + 1) % o.log_every;
      result.final_loss = window / static_cast<double>(span);
      window = 0;
      if (o.log) o.log(step + 1, result.final_loss);
    }
  }
  for (auto& p : teacher->parameters()) p.set_requires_grad(false);
  teacher->eval();

  torch::NoGradGuard no_grad;
  const auto logits = heads->scene(teacher_features(teacher, held_out.images));  // [N, T, C]
  const auto truth = held_out.labels.argmax(-1);
  result.patch_accuracy = (logits.argmax(-1) == truth).to(torch::kFloat64).mean().item<double>();
  // Patches a block shows in (a 2.5 cm block covers a fraction of one): the colour the scene
  // head ranks first among the colours is the block's.
  const int64_t first = sim::kFirstColorClass;
  const auto colour_labels = held_out.labels.slice(-1, first);
  const auto shows_block = colour_labels.amax(-1) > 0;
  const auto colour_hit = logits.slice(-1, first).argmax(-1) == colour_labels.argmax(-1);
  result.block_patches = shows_block.sum().item<int64_t>();
  result.block_patch_accuracy = colour_hit.masked_select(shows_block).to(torch::kFloat64).mean().item<double>();
  result.teacher = teacher;
  return result;
}

TeacherProbe probe_teacher(Radio& teacher, const SceneSet& scenes, int64_t folds) {
  check(scenes.size() >= 2 * folds, "teacher probe: ", scenes.size(), " scenes for ", folds, " folds");
  torch::NoGradGuard no_grad;
  const auto single = (scenes.distractors == 0).nonzero().flatten();
  check(single.size(0) >= 2 * folds, "teacher probe: ", single.size(0), " scenes without distractors for ", folds,
        " folds");
  const auto images = scenes.images.index_select(0, single);
  const auto features = teacher_features(teacher, images).to(torch::kFloat64);  // [N, T, D]
  const auto flat = features.flatten(1);                                        // [N, T D]
  TeacherProbe probe;
  probe.scenes = single.size(0);
  // Colour is local and the block moves: a max over tokens keeps it wherever it is (the
  // diagnostics' colour decodability reads the same pooling).
  const auto colour = linear_decodability(std::get<0>(features.max(1)), scenes.color.index_select(0, single), folds);
  probe.color_accuracy = colour.accuracy;
  probe.color_chance = colour.chance;
  const auto xy = scenes.block_xy.index_select(0, single).to(torch::kFloat64);
  const auto predicted = cross_fit_regression(flat, xy, folds);
  const auto rmse = [](const torch::Tensor& err) { return 100 * std::sqrt(err.pow(2).sum(1).mean().item<double>()); };
  probe.position_rmse_cm = rmse(predicted - xy);
  probe.position_spread_cm = rmse(xy - xy.mean(0, true));
  return probe;
}

void save_teacher(Radio& teacher, const std::filesystem::path& path,
                  const std::map<std::string, std::string>& metadata) {
  std::vector<std::pair<std::string, torch::Tensor>> tensors;
  for (const auto& item : teacher->named_parameters(true))
    tensors.emplace_back("radio_model." + item.key(), item.value());
  for (const auto& item : teacher->named_buffers(true)) tensors.emplace_back("radio_model." + item.key(), item.value());
  save_tensors(path, tensors, metadata);
}

}  // namespace fibertune::pretrain
