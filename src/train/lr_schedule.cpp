#include "train/lr_schedule.h"

#include <algorithm>
#include <cmath>
#include <numbers>

#include "core/error.h"

namespace fibertune {

LrScheduleOptions resolve_schedule(LrScheduleOptions options, int64_t total_steps) {
  check(options.warmup_steps >= 0, "schedule.warmup_steps must be >= 0, got ", options.warmup_steps);
  check(options.peak_lr > 0, "schedule.peak_lr must be > 0, got ", options.peak_lr);
  check(options.decay_lr >= 0 && options.decay_lr <= options.peak_lr,
        "schedule.decay_lr must be in [0, schedule.peak_lr], got ", options.decay_lr);
  if (options.kind == LrScheduleKind::kCosine) {
    check(options.decay_steps > 0, "schedule.decay_steps must be > 0, got ", options.decay_steps);
    // ref: LeRobot CosineDecayWithWarmupSchedulerConfig.build: int(warmup * steps / decay).
    if (options.scale_to_steps && total_steps > 0 && total_steps < options.decay_steps) {
      options.warmup_steps = options.warmup_steps * total_steps / options.decay_steps;
      options.decay_steps = total_steps;
    }
  }
  options.scale_to_steps = false;  // resolved
  return options;
}

double learning_rate(const LrScheduleOptions& o, int64_t step) {
  const auto w = static_cast<double>(o.warmup_steps);
  if (step < o.warmup_steps) {
    // Linear from peak / (W + 1) at step 0 to peak at step W. Step 0 returns the start factor
    // itself, as LeRobot does: (start - 1) * 1 + 1 would lose its low bits to cancellation.
    const double start = 1.0 / (w + 1.0);
    if (step <= 0) return o.peak_lr * start;
    const double frac = 1.0 - static_cast<double>(step) / w;
    return o.peak_lr * ((start - 1.0) * frac + 1.0);
  }
  if (o.kind == LrScheduleKind::kConstant) return o.peak_lr;
  const auto d = static_cast<double>(o.decay_steps);
  const double s = std::min(static_cast<double>(step), d);
  const double cosine = 0.5 * (1.0 + std::cos(std::numbers::pi * s / d));
  const double alpha = o.decay_lr / o.peak_lr;
  return o.peak_lr * ((1.0 - alpha) * cosine + alpha);
}

std::string lr_schedule_kind_name(LrScheduleKind kind) {
  return kind == LrScheduleKind::kCosine ? "cosine" : "constant";
}

LrScheduleKind parse_lr_schedule_kind(const std::string& name) {
  if (name == "cosine") return LrScheduleKind::kCosine;
  if (name == "constant") return LrScheduleKind::kConstant;
  fail("unknown learning-rate schedule '", name, "' (known: cosine, constant)");
}

}  // namespace fibertune
