// Resolving a training run's options from config files and `key=value` overrides, with a
// protocol preset (paper Table B.4) underneath the explicit keys:
//
//   defaults  <  train.preset's row  <  --config files and --key=value overrides, in order
//
// The sources are read once only to learn train.preset; the preset is then applied to fresh
// defaults and the sources are read again on top, so a key the user writes always wins over
// the preset, wherever in the sources the preset is named.
#pragma once

#include <string>
#include <vector>

#include "core/config.h"
#include "objective/schedule.h"
#include "train/trainer.h"

namespace fibertune {

// One configuration source: a TOML file, or one `key=value` override (the command line's
// `--key=value` without the dashes).
struct ConfigSource {
  enum class Kind { kFile, kOverride };
  Kind kind = Kind::kFile;
  std::string value;  // the file path, or the assignment
};

// Sets what a row of Table B.4 fixes: data.batch_size, train.grad_accum, train.steps, the
// learning-rate schedule (optim.lr and schedule.peak_lr, decay_lr, warmup_steps, kind, and
// decay_steps = steps so the cosine spans the run as in the paper) and the aux schedule
// (objective.lambda_* and its warm-up and decay). The row's GPU count is not a setting: it is
// the device count the paper used (the per-device batch is what the preset sets).
void apply_protocol_preset(const ProtocolPreset& preset, TrainOptions& options);

// With train.preset set: a warning when this run's samples per optimiser step (data.batch_size
// x train.grad_accum x world_size ranks) differ from the paper's row (per-device batch x
// accumulation x its GPU count), saying how to match it; empty when they agree or no preset is set.
std::string effective_batch_warning(const TrainOptions& options, int64_t world_size);

// Fills `options` from `sources` as described above and returns the Config bound to it (for
// to_toml, help and was_set; it refers to `options`, which must outlive it). Throws
// fibertune::Error naming the source and key on any bad source, and naming train.preset's
// value, with the known names, for an unknown preset.
Config resolve_train_options(const std::vector<ConfigSource>& sources, TrainOptions& options);

}  // namespace fibertune
