// The training engine: fine-tunes a Policy on a LeRobot dataset with the task loss alone
// (variant baseline) or with FiberTune's terms (paper Eq. 8), under a controlled protocol: the
// same init, data order and budget for every variant of one seed.
//
// One optimiser step = grad_accum micro-batches of data.batch_size samples on each of
// world_size ranks. For each micro-batch:
//   policy.forward_train(batch, hook) -> task loss L_task, hooked tokens R [B, T, d]
//   teacher.encode(hooked camera image) -> Z [B, T_t, d_t], paired to T
//   objective.compute(R, Z, A, step) -> weighted aux loss (probe updated on this micro-batch,
//       paper Appendix B.4: "computed on each forward micro-batch")
//   backward((L_task + aux) / grad_accum)
// then gradients are averaged over ranks, clipped, and AdamW steps at the schedule's rate:
//   lr(s) = optim.lr * learning_rate(resolve_schedule(schedule, steps), s) / schedule.peak_lr
// (LeRobot's rule: the scheduler is a factor on the optimiser's rate; the two peaks agree in
// the defaults and every preset, and then lr(s) is the schedule's value).
// The probe target A [B, k] is the first action of the chunk (normalised, real dims).
//
// The flow-matching draw of micro-batch m of step s comes from a generator seeded with
// derive_key({seed, kFlow, s, m, 0}) (the 0 held the rank once; keeping it keeps one-rank runs'
// draws): each rank draws for the whole global micro-batch and keeps its rows (nn/batch.h), so
// a sample's noise and time depend on its place in the global batch, and 2 ranks x 4 samples
// draw what 1 rank x 8 does. No generator state needs saving, and a resumed run draws exactly
// what the uninterrupted run would have. Together with the loader's resumable
// order, the checkpointed optimiser and objective state and the saved weights, resuming from a
// checkpoint reproduces the uninterrupted run's parameters bit for bit (on the same machine and
// thread count).
//
// Outputs in train.output_dir: config.toml (resolved), run.json (seed, git revision, library
// versions, command line), metrics.jsonl (one JSON object per logged step: step, lr, task
// loss, aux terms, lambda_align/rank, rho_aux, H_shape, the filter's removed energy, the
// probe's MSE, the alignment cosine reached, grad norm, samples/s, the step's batch_hash and
// batch_chain),
// checkpoints/.
// `step` in metrics is the 0-based index of the optimiser step; step 0 and every multiple of
// log_every are logged, and the last step. A checkpoint of N completed steps holds steps
// 0 .. N-1; resuming from it drops metrics lines with step >= N (written after it by the
// interrupted run) before appending.
#pragma once

#include <cmath>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/config.h"
#include "data/loader.h"
#include "models/policy.h"
#include "models/teacher.h"
#include "objective/objective.h"
#include "train/adamw.h"
#include "train/distributed.h"
#include "train/lr_schedule.h"

namespace fibertune {

// Dataset and preprocessing (TOML keys `data.*`, next to the LoaderOptions keys).
struct TrainDataOptions {
  std::filesystem::path dataset;  // data.dataset: a LeRobot v2.1/v3.0 directory
  // data.camera_keys: dataset camera keys filling the policy's slots in order ("" = an empty
  // slot); empty: every dataset camera in order.
  std::vector<std::string> camera_keys;
  // data.val_fraction: share of episodes held out (data/split.h, keyed by data.seed); 0 trains
  // on all. The held-out episode indices are recorded in run.json; train.val_every logs the
  // task loss on a fixed set of their frames (train/validation.h).
  double val_fraction = 0;
  // batch size, workers, seed, norms, ... The trainer sets image_size, action_horizon and the
  // maximum widths from the policy, the cameras from camera_keys, the episodes from the split,
  // the statistics from the dataset and world_size / rank from the process group: those are
  // not configuration keys.
  LoaderOptions loader;
  AugmentOptions augment;  // data.augment.*: openpi's training augmentation
};

struct TrainOptions {
  std::filesystem::path output_dir;  // train.output_dir: the run directory (required)
  int64_t steps = 6000;              // train.steps: optimiser steps (paper Table B.4)
  int64_t grad_accum = 4;            // train.grad_accum: micro-batches per step
  uint64_t seed = 1000;              // train.seed: init, data order, flow noise
  std::string device = "cpu";        // train.device: "cpu", "cuda", "cuda:N" (N = local rank by default)
  int64_t log_every = 10;            // train.log_every: steps between metrics lines
  int64_t val_every = 0;             // train.val_every: steps between validation losses (0: off)
  // train.diagnose_every: steps between the paper's diagnostics (diagnostics/cross_fit.h) on the
  // validation set's frames, with the teacher loaded for every variant (0: off).
  int64_t diagnose_every = 0;
  int64_t val_batches = 4;    // train.val_batches: batches in the fixed validation set
  int64_t save_every = 1000;  // train.save_every: steps between checkpoints (and at the end)
  int keep_last = 2;          // train.keep_last: checkpoints kept (0: all)
  // train.resume: continue from output_dir's last checkpoint when one exists (the default: a
  // re-run of an interrupted command resumes). false with an existing checkpoint is an error
  // naming it, so a run never silently overwrites another.
  bool resume = true;
  // train.preset: a protocol preset of paper Table B.4 (objective/schedule.h) applied before the
  // explicit keys (see apply_protocol_preset in train/train_config.h); empty: none.
  std::string preset;
  // The invoking command line, recorded in run.json (not a configuration key).
  std::vector<std::string> command_line;
  PolicyHook hook;  // hook.layer, hook.camera
  PolicyOptions policy;
  TeacherOptions teacher;
  ObjectiveOptions objective;  // objective.variant, coefficients, probe (presets: train.preset)
  AdamWOptions optim;
  LrScheduleOptions schedule;
  TrainDataOptions data;
  DistributedOptions distributed;
};

// Binds every field above to its TOML key with its help line (one place for the whole tree).
void bind_train_options(Config& config, TrainOptions& options);

struct StepMetrics {
  int64_t step = 0;
  double lr = 0;
  double task_loss = 0;
  double aux_weighted = 0;  // 0 for baseline
  double align = std::nan(""), rank = std::nan("");
  double lambda_align = 0, lambda_rank = 0;
  double rho_aux = std::nan("");  // Appendix B.5
  double h_shape = std::nan("");
  double removed_energy = std::nan("");  // ||R P||^2 / ||R||^2 (variants that filter)
  double probe_mse = std::nan("");       // the online probe's MSE before its update
  double align_cosine = std::nan("");    // mean cos(Y, Z~) reached: -L_align (Eq. 6)
  double grad_norm = 0;
  double samples_per_s = 0;
  double val_task_loss = std::nan("");  // train.val_every steps (validation.h)
  // train.diagnose_every steps: the diagnostics of the validation frames (NaN otherwise).
  double diag_probe_r2 = std::nan(""), diag_residual_cka = std::nan(""), diag_residual_effective_rank = std::nan("");
  double diag_h_shape = std::nan("");
  // The step's micro-batches on rank 0, hashed in turn (data/batch_hash.h), and the chain of
  // every step's hash from step 0 to this one: equal across the arms of a controlled comparison
  // when they saw the same batches (the chain: at every step up to this one).
  std::string batch_hash, batch_chain;
  nlohmann::json to_json() const;
};

struct TrainResult {
  int64_t steps_done = 0;    // total optimiser steps in the run directory
  int64_t resumed_from = 0;  // 0 for a fresh run
  std::filesystem::path last_checkpoint;
  std::vector<StepMetrics> logged;  // the metrics lines of this invocation
};

// Runs (or resumes) training. `on_step` is called on rank 0 after each logged step. Throws
// fibertune::Error on any configuration or data problem before the first step (naming the key
// or file), and on a non-finite loss (naming the step; the last checkpoint stays intact).
TrainResult train(const TrainOptions& options, const std::function<void(const StepMetrics&)>& on_step = {});

}  // namespace fibertune
