// Every setting of a training run bound to its TOML key (train/trainer.h, train/train_config.h).
#include "train/train_config.h"

#include <string>
#include <utility>
#include <vector>

#include <fmt/format.h>

#include "core/error.h"
#include "data/normalize.h"
#include "objective/action_probe.h"
#include "objective/variant.h"

namespace fibertune {
namespace {

std::vector<std::pair<std::string, Variant>> variant_names() {
  std::vector<std::pair<std::string, Variant>> out;
  for (Variant v : all_variants()) out.emplace_back(std::string(variant_name(v)), v);
  return out;
}

std::vector<std::pair<std::string, NormMode>> norm_names() {
  std::vector<std::pair<std::string, NormMode>> out;
  for (auto m : {NormMode::kIdentity, NormMode::kMeanStd, NormMode::kMinMax, NormMode::kQuantiles})
    out.emplace_back(std::string(norm_mode_name(m)), m);
  return out;
}

std::vector<std::pair<std::string, ProbeSolver>> solver_names() {
  std::vector<std::pair<std::string, ProbeSolver>> out;
  for (auto s : {ProbeSolver::kRecursiveLeastSquares, ProbeSolver::kAdam, ProbeSolver::kSgd})
    out.emplace_back(std::string(probe_solver_name(s)), s);
  return out;
}

void bind_run(Config& c, TrainOptions& o) {
  c.bind("train.output_dir", o.output_dir, "run directory: config, metrics and checkpoints (required)");
  c.bind("train.preset", o.preset,
         "protocol preset of paper Table B.4 applied under the explicit keys (e.g. libero-pi05-adapted); "
         "empty: none");
  c.bind("train.steps", o.steps, "optimiser steps");
  c.bind("train.grad_accum", o.grad_accum, "micro-batches accumulated per optimiser step");
  c.bind("train.seed", o.seed, "run seed: flow-matching noise and time draws");
  c.bind("train.device", o.device, "cpu, cuda or cuda:N (cuda: the local rank's GPU)");
  c.bind("train.log_every", o.log_every, "steps between metrics lines (step 0 and the last are logged too)");
  c.bind("train.val_every", o.val_every,
         "steps between validation task losses on data.val_fraction's episodes (0: off; the last step too)");
  c.bind(
      "train.diagnose_every", o.diagnose_every,
      "steps between the paper's diagnostics on the validation set (residual CKA, effective rank, probe R^2; 0: off)");
  c.bind("train.val_batches", o.val_batches, "batches of the fixed validation set (drawn once, fixed noise)");
  c.bind("train.save_every", o.save_every, "steps between checkpoints (one is written at the end too)");
  c.bind("train.keep_last", o.keep_last, "checkpoints kept (0: all)");
  c.bind("train.resume", o.resume, "continue from the run directory's last checkpoint; false fails when one exists");
  c.bind("hook.layer", o.hook.layer,
         "prefix layer whose image tokens the objective acts on (-1: the policy's default)");
  c.bind("hook.camera", o.hook.camera, "camera slot whose image tokens the objective acts on");
}

void bind_policy(Config& c, PolicyOptions& p) {
  c.bind("policy.name", p.name, "named policy config (pi05, pi05-tiny)");
  c.bind("policy.pretrained", p.pretrained,
         "LeRobot-format directory (config.json + model.safetensors) to start from; empty: random init");
  c.bind("policy.init_seed", p.init_seed, "seed of the random initialisation (without policy.pretrained)");
  c.bind("policy.tokenizer", p.tokenizer,
         "SentencePiece model (PaliGemma's tokenizer.model); empty: the shipped tiny tokenizer (tiny configs only)");
  c.bind("policy.dtype", p.dtype, "float32, or bfloat16 (CUDA)");
  c.bind("policy.freeze_vision_encoder", p.freeze_vision_encoder, "keep the vision tower frozen (LeRobot's option)");
  c.bind("policy.train_expert_only", p.train_expert_only, "train only the action expert (LeRobot's option)");
  c.bind("policy.gradient_checkpointing", p.gradient_checkpointing,
         "recompute each layer's activations in the backward pass (less memory, ~30% more compute)");
  c.bind("policy.discrete_state", p.discrete_state,
         "put the discretised state in the prompt (openpi's pi05_libero sets false)");
}

void bind_teacher(Config& c, TeacherOptions& t) {
  c.bind("teacher.name", t.name, "RADIO variant (radio-l, radio-tiny); used by aligning variants only");
  c.bind("teacher.weights", t.weights,
         "RADIO safetensors (file or sharded index); empty: random init (meaningless; tests only)");
  c.bind("teacher.init_seed", t.init_seed, "seed of the random initialisation (without teacher.weights)");
  c.bind("teacher.image_size", t.image_size,
         "side the teacher sees (multiple of its patch); 0: the policy's, rounded down to the patch");
  c.bind("teacher.dtype", t.dtype, "float32, or bfloat16 (CUDA)");
}

void bind_objective(Config& c, ObjectiveOptions& o) {
  c.bind_enum("objective.variant", o.variant, variant_names(),
              "baseline (task loss only) or an ablation variant of paper Table 4 (fibertune: Eq. 8)");
  c.bind("objective.eta", o.eta, "ridge of the probe filter (Eq. 5)");
  c.bind("objective.adapter_hidden", o.adapter_hidden, "hidden width h of the fixed adapter g");
  c.bind("objective.adapter_seed", o.adapter_seed, "seed of the fixed adapter's random weights");
  c.bind_enum("objective.probe.solver", o.probe.solver, solver_names(),
              "online probe solver: rls (exponentially weighted least squares), adam or sgd");
  c.bind("objective.probe.forgetting", o.probe.forgetting, "RLS forgetting factor per micro-batch (window ~1/(1-x))");
  c.bind("objective.probe.ridge", o.probe.ridge, "RLS ridge: delta = ridge * tr(S_rr) / d");
  c.bind("objective.probe.learning_rate", o.probe.learning_rate, "adam / sgd probe learning rate");
  auto& a = o.schedule;
  c.bind("objective.lambda_align", a.lambda_align, "peak coefficient of L_align (Eq. 8)");
  c.bind("objective.lambda_rank", a.lambda_rank, "peak coefficient of L_rank (Eq. 8)");
  c.bind("objective.aux_warmup_steps", a.warmup_steps, "steps of the coefficients' linear warm-up from 0");
  c.bind("objective.decay_start", a.decay_start, "step where the coefficients start to decay");
  c.bind("objective.decay_end", a.decay_end, "step where the decay reaches decay_to");
  c.bind("objective.decay_to", a.decay_to, "coefficient factor after the decay, in [0, 1]");
  c.bind_enum("objective.decay_shape", a.shape, {{"linear", DecayShape::kLinear}, {"cosine", DecayShape::kCosine}},
              "shape of the decay between decay_start and decay_end");
}

void bind_optim(Config& c, AdamWOptions& o, LrScheduleOptions& s) {
  c.bind("optim.lr", o.lr, "peak learning rate (the schedule is a factor on it)");
  c.bind("optim.beta1", o.beta1, "AdamW beta1");
  c.bind("optim.beta2", o.beta2, "AdamW beta2");
  c.bind("optim.eps", o.eps, "AdamW epsilon");
  c.bind("optim.weight_decay", o.weight_decay, "decoupled weight decay");
  c.bind("optim.grad_clip_norm", o.grad_clip_norm, "global gradient-norm clip (0: off)");
  c.bind_enum("schedule.kind", s.kind, {{"cosine", LrScheduleKind::kCosine}, {"constant", LrScheduleKind::kConstant}},
              "learning-rate schedule: warm-up then cosine decay, or warm-up then constant");
  c.bind("schedule.warmup_steps", s.warmup_steps, "linear warm-up steps (from peak/(warmup+1))");
  c.bind("schedule.decay_steps", s.decay_steps, "cosine decay length in absolute steps");
  c.bind("schedule.peak_lr", s.peak_lr,
         "schedule peak; with decay_lr it sets the floor ratio (keep equal to optim.lr)");
  c.bind("schedule.decay_lr", s.decay_lr, "cosine floor reached at decay_steps");
  c.bind("schedule.scale_to_steps", s.scale_to_steps,
         "LeRobot's rule for runs shorter than decay_steps: scale warm-up and decay to the run");
}

void bind_data(Config& c, TrainDataOptions& d) {
  c.bind("data.dataset", d.dataset, "LeRobot v2.1 / v3.0 dataset directory (required)");
  c.bind("data.camera_keys", d.camera_keys,
         "dataset camera keys filling the policy's camera slots in order (\"\": empty slot); empty: all");
  c.bind("data.val_fraction", d.val_fraction, "share of episodes held out for validation (0: train on all)");
  auto& l = d.loader;
  c.bind("data.batch_size", l.batch_size, "samples per micro-batch on each rank");
  c.bind("data.seed", l.seed, "seed of the frame order, the augmentation and the validation split");
  c.bind("data.num_workers", l.num_workers, "loader threads (0: load inside the training thread)");
  c.bind("data.prefetch_batches", l.prefetch_batches, "batches prepared ahead, at most");
  c.bind("data.shuffle", l.shuffle, "a fresh random frame order each epoch");
  c.bind("data.drop_last", l.drop_last, "drop each epoch's last partial batch (needed with several ranks)");
  c.bind("data.pin_memory", l.pin_memory, "page-locked batches for overlapped host-to-GPU copies (CUDA)");
  c.bind("data.epochs", l.epochs, "stop after this many epochs even before train.steps (0: no limit)");
  c.bind("data.state_key", l.state_key, "dataset key of the state vector");
  c.bind("data.action_key", l.action_key, "dataset key of the action vector");
  c.bind_enum("data.state_norm", l.state_norm, norm_names(), "state normalisation");
  c.bind_enum("data.action_norm", l.action_norm, norm_names(), "action normalisation");
  c.bind("data.delta_action_dims", l.delta_action_dims,
         "action dimensions trained as offsets from the current state (openpi DeltaActions; e.g. the joints, "
         "not the gripper); empty: absolute");
  auto& a = d.augment;
  c.bind("data.augment.enabled", a.enabled, "openpi's training augmentation");
  c.bind("data.augment.crop_scale", a.crop_scale, "crop side / image side (non-wrist cameras)");
  c.bind("data.augment.max_rotation_deg", a.max_rotation_deg, "rotation drawn in [-x, x] degrees (non-wrist)");
  c.bind("data.augment.brightness", a.brightness, "brightness factor in [1 - x, 1 + x]");
  c.bind("data.augment.contrast", a.contrast, "contrast factor in [1 - x, 1 + x]");
  c.bind("data.augment.saturation", a.saturation, "saturation factor in [1 - x, 1 + x]");
}

void bind_distributed(Config& c, DistributedOptions& d) {
  c.bind("distributed.backend", d.backend, "auto (NCCL on CUDA, else Gloo), gloo or nccl");
  c.bind("distributed.timeout_s", d.timeout_s, "seconds a collective or the rendezvous may wait");
}

}  // namespace

void bind_train_options(Config& config, TrainOptions& options) {
  bind_run(config, options);
  bind_policy(config, options.policy);
  bind_teacher(config, options.teacher);
  bind_objective(config, options.objective);
  bind_optim(config, options.optim, options.schedule);
  bind_data(config, options.data);
  bind_distributed(config, options.distributed);
}

std::string effective_batch_warning(const TrainOptions& options, int64_t world_size) {
  if (options.preset.empty()) return {};
  const auto& row = protocol_preset(options.preset);
  const int64_t paper = row.batch_size * row.accumulation * row.gpus;
  const int64_t run = options.data.loader.batch_size * options.grad_accum * world_size;
  if (paper == run) return {};
  return fmt::format(
      "train.preset {}: the paper trains on {} x {} x {} GPU{} = {} samples per step; this run takes {} x {} x {} "
      "rank{} = {} (set train.grad_accum or data.batch_size, or run {} ranks, to match)",
      row.name, row.batch_size, row.accumulation, row.gpus, row.gpus == 1 ? "" : "s", paper,
      options.data.loader.batch_size, options.grad_accum, world_size, world_size == 1 ? "" : "s", run, row.gpus);
}

void apply_protocol_preset(const ProtocolPreset& preset, TrainOptions& options) {
  options.preset = preset.name;
  options.data.loader.batch_size = preset.batch_size;
  options.grad_accum = preset.accumulation;
  options.steps = preset.steps;
  options.optim.lr = preset.lr_peak;
  options.schedule.peak_lr = preset.lr_peak;
  options.schedule.decay_lr = preset.lr_final;
  options.schedule.warmup_steps = preset.lr_warmup_steps;
  options.schedule.kind = preset.lr_shape == LrShape::kCosine ? LrScheduleKind::kCosine : LrScheduleKind::kConstant;
  // ref: paper Table B.4: the cosine reaches lr_final at the end of the run; with decay_steps =
  // steps LeRobot's scale_to_steps rule leaves the row's warm-up as it is.
  options.schedule.decay_steps = preset.steps;
  options.objective.schedule = preset.aux;
}

Config resolve_train_options(const std::vector<ConfigSource>& sources, TrainOptions& options) {
  const auto load = [&sources](Config& config) {
    for (const auto& source : sources) {
      if (source.kind == ConfigSource::Kind::kFile)
        config.load_file(source.value);
      else
        config.set(source.value);
    }
  };
  std::string preset;
  {
    TrainOptions scratch;
    Config first;
    bind_train_options(first, scratch);
    load(first);
    preset = scratch.preset;
  }
  options = TrainOptions{};
  if (!preset.empty()) {
    const ProtocolPreset* row = nullptr;
    try {
      row = &protocol_preset(preset);
    } catch (const Error& e) {
      fail("train.preset: ", e.what());
    }
    apply_protocol_preset(*row, options);
  }
  Config config;
  bind_train_options(config, options);
  load(config);
  return config;
}

}  // namespace fibertune
