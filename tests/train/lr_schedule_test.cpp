// The learning-rate schedules against LeRobot's CosineDecayWithWarmupSchedulerConfig. The
// reference values are LeRobot's lr_lambda (optim/schedulers.py) times the peak for
// (W = 1000, D = 30000, peak 2.5e-5, floor 2.5e-6), printed by:
//   python3 -c "
//   import math; W, D, p, f = 1000, 30000, 2.5e-5, 2.5e-6
//   def lam(s):
//     if s < W: return 1 / (W + 1) if s <= 0 else (1 / (W + 1) - 1) * (1 - s / W) + 1
//     a = f / p; return (1 - a) * 0.5 * (1 + math.cos(math.pi * min(s, D) / D)) + a
//   [print(s, repr(p * lam(s))) for s in (0, 1, W - 1, W, 15000, D, 40000)]"
#include <gtest/gtest.h>

#include "support/test_support.h"
#include "train/lr_schedule.h"

namespace fibertune {
namespace {

using testing::expect_error;

TEST(LrSchedule, LeRobotCosineValues) {
  const auto o = resolve_schedule(LrScheduleOptions{}, 30000);  // the defaults: W 1000, D 30000
  ASSERT_EQ(o.warmup_steps, 1000);
  ASSERT_EQ(o.decay_steps, 30000);
  EXPECT_DOUBLE_EQ(learning_rate(o, 0), 2.4975024975024977e-08);  // peak / (W + 1)
  EXPECT_DOUBLE_EQ(learning_rate(o, 1), 4.995004995004826e-08);
  EXPECT_DOUBLE_EQ(learning_rate(o, 999), 2.497502497502498e-05);
  EXPECT_DOUBLE_EQ(learning_rate(o, 1000), 2.4938371322893075e-05);  // cosine on the absolute step
  EXPECT_DOUBLE_EQ(learning_rate(o, 15000), 1.3750000000000002e-05);
  EXPECT_DOUBLE_EQ(learning_rate(o, 30000), 2.5e-06);
  EXPECT_DOUBLE_EQ(learning_rate(o, 40000), 2.5e-06);  // held at the floor
}

TEST(LrSchedule, WarmupIsLinearAndCosineIsMonotone) {
  const auto o = resolve_schedule(LrScheduleOptions{}, 30000);
  // Warm-up: lr(s) = peak (s + 1) / (W + 1), exactly linear.
  for (int64_t s : {0, 10, 500, 998})
    EXPECT_NEAR(learning_rate(o, s), 2.5e-5 * static_cast<double>(s + 1) / 1001.0, 1e-18) << s;
  double previous = learning_rate(o, 1000);
  for (int64_t s = 1100; s <= 30000; s += 100) {
    const double lr = learning_rate(o, s);
    EXPECT_LT(lr, previous) << s;
    previous = lr;
  }
}

TEST(LrSchedule, ShortRunsScaleWarmupAndDecay) {
  // LeRobot: steps = 3000 gives warm-up int(1000 * 3000 / 30000) = 100 and decay 3000.
  const auto o = resolve_schedule(LrScheduleOptions{}, 3000);
  EXPECT_EQ(o.warmup_steps, 100);
  EXPECT_EQ(o.decay_steps, 3000);
  EXPECT_FALSE(o.scale_to_steps);
  EXPECT_DOUBLE_EQ(learning_rate(o, 0), 2.5e-5 / 101.0);
  EXPECT_DOUBLE_EQ(learning_rate(o, 1500), 1.3750000000000002e-05);
  EXPECT_DOUBLE_EQ(learning_rate(o, 3000), 2.5e-6);
  EXPECT_EQ(resolve_schedule(LrScheduleOptions{}, 3001).warmup_steps, 100);  // truncated
  // Runs as long as decay_steps or longer, and scaling switched off, keep the options.
  EXPECT_EQ(resolve_schedule(LrScheduleOptions{}, 100000).decay_steps, 30000);
  LrScheduleOptions fixed;
  fixed.scale_to_steps = false;
  const auto f = resolve_schedule(fixed, 3000);
  EXPECT_EQ(f.warmup_steps, 1000);
  EXPECT_EQ(f.decay_steps, 30000);
}

TEST(LrSchedule, ConstantHoldsThePeakAfterWarmup) {
  LrScheduleOptions c;
  c.kind = LrScheduleKind::kConstant;
  c.warmup_steps = 10;
  c.peak_lr = 5e-4;
  const auto o = resolve_schedule(c, 100);
  EXPECT_EQ(o.warmup_steps, 10);  // no scaling: there is no decay to span
  EXPECT_DOUBLE_EQ(learning_rate(o, 0), 5e-4 / 11.0);
  EXPECT_DOUBLE_EQ(learning_rate(o, 9), 5e-4 * 10.0 / 11.0);
  EXPECT_DOUBLE_EQ(learning_rate(o, 10), 5e-4);
  EXPECT_DOUBLE_EQ(learning_rate(o, 1000000), 5e-4);
  LrScheduleOptions none = c;
  none.warmup_steps = 0;
  EXPECT_DOUBLE_EQ(learning_rate(resolve_schedule(none, 100), 0), 5e-4);
}

TEST(LrSchedule, KindNamesRoundTrip) {
  for (auto kind : {LrScheduleKind::kCosine, LrScheduleKind::kConstant})
    EXPECT_EQ(parse_lr_schedule_kind(lr_schedule_kind_name(kind)), kind);
  expect_error([] { parse_lr_schedule_kind("linear"); }, {"'linear'", "cosine, constant"});
}

TEST(LrSchedule, InvalidOptionsNameTheirKey) {
  LrScheduleOptions o;
  o.warmup_steps = -1;
  expect_error([&] { resolve_schedule(o, 10); }, {"schedule.warmup_steps", "-1"});
  o = {};
  o.peak_lr = 0;
  expect_error([&] { resolve_schedule(o, 10); }, {"schedule.peak_lr"});
  o = {};
  o.decay_lr = 1.0;
  expect_error([&] { resolve_schedule(o, 10); }, {"schedule.decay_lr"});
  o = {};
  o.decay_steps = 0;
  expect_error([&] { resolve_schedule(o, 10); }, {"schedule.decay_steps"});
}

}  // namespace
}  // namespace fibertune
