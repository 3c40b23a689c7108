// Learning-rate schedules of paper Table B.4: linear warm-up then cosine decay to a floor
// (pi0.5, LeRobot's CosineDecayWithWarmupSchedulerConfig), or warm-up then constant
// (OpenVLA-OFT).
#pragma once

#include <cstdint>
#include <string>

namespace fibertune {

enum class LrScheduleKind { kCosine, kConstant };

// TOML keys `schedule.*`.
struct LrScheduleOptions {
  LrScheduleKind kind = LrScheduleKind::kCosine;  // schedule.kind: "cosine" or "constant"
  int64_t warmup_steps = 1000;                    // schedule.warmup_steps
  int64_t decay_steps = 30000;                    // schedule.decay_steps (cosine)
  double peak_lr = 2.5e-5;                        // schedule.peak_lr
  double decay_lr = 2.5e-6;                       // schedule.decay_lr: the floor the cosine reaches at decay_steps
  // schedule.scale_to_steps: LeRobot's rule for runs shorter than decay_steps: warm-up scales
  // by steps / decay_steps (truncated) and the decay spans the run.
  bool scale_to_steps = true;
};

// The options a run of `total_steps` optimiser steps uses (scale_to_steps applied).
LrScheduleOptions resolve_schedule(LrScheduleOptions options, int64_t total_steps);

// The learning rate of optimiser step `step` (0-based) under resolved options. ref: LeRobot
// optim/schedulers.py: warm-up factor 1/(W+1) at step 0 rising linearly to 1 at W; then
// alpha + (1 - alpha) * 0.5 (1 + cos(pi min(step, D) / D)), alpha = decay_lr / peak_lr, on the
// absolute step (not step - W). Constant: the same warm-up, then peak_lr.
double learning_rate(const LrScheduleOptions& options, int64_t step);

std::string lr_schedule_kind_name(LrScheduleKind kind);
LrScheduleKind parse_lr_schedule_kind(const std::string& name);  // throws on an unknown name

}  // namespace fibertune
