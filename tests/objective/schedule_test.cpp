#include <cmath>

#include <gtest/gtest.h>

#include "core/error.h"
#include "objective/pressure.h"
#include "objective/schedule.h"

namespace fibertune {
namespace {

TEST(AuxSchedule, WarmupFromZeroThenDecayToHalf) {
  const AuxSchedule s;
  EXPECT_DOUBLE_EQ(s.factor(0), 0.0);
  EXPECT_DOUBLE_EQ(s.factor(500), 0.5);
  EXPECT_DOUBLE_EQ(s.factor(1000), 1.0);
  EXPECT_DOUBLE_EQ(s.factor(3000), 1.0);
  EXPECT_DOUBLE_EQ(s.factor(4500), 0.75);  // linear: half-way through the decay
  EXPECT_DOUBLE_EQ(s.factor(6000), 0.5);
  EXPECT_DOUBLE_EQ(s.factor(9000), 0.5);
  EXPECT_DOUBLE_EQ(s.align_at(2000), 0.0125);
  EXPECT_DOUBLE_EQ(s.rank_at(2000), 0.00625);
}

TEST(AuxSchedule, CosineDecayIsFlatAtBothEnds) {
  AuxSchedule s;
  s.shape = DecayShape::kCosine;
  EXPECT_NEAR(s.factor(4500), 0.75, 1e-12);
  // 100 steps into (and before the end of) the 3000-step decay, a linear ramp has moved by
  // 0.5 * 100/3000 = 0.0167; the cosine ramp by 0.5 * (1 - cos(pi/30)) / 2 = 0.00137.
  EXPECT_NEAR(s.factor(3100), 1.0 - 0.25 * (1 - std::cos(M_PI / 30)), 1e-12);
  EXPECT_NEAR(s.factor(5900), 0.5 + 0.25 * (1 - std::cos(M_PI / 30)), 1e-12);
  EXPECT_DOUBLE_EQ(s.factor(6000), 0.5);
}

TEST(AuxSchedule, RejectsInconsistentFields) {
  AuxSchedule s;
  s.decay_end = s.decay_start;
  EXPECT_THROW(s.validate(), Error);
  s = AuxSchedule{};
  s.lambda_rank = -1;
  EXPECT_THROW(s.validate(), Error);
}

TEST(ProtocolPresets, MatchPaperTableB4) {
  EXPECT_EQ(protocol_presets().size(), 7u);
  const auto& so101 = protocol_preset("so101-pi05");
  EXPECT_DOUBLE_EQ(so101.aux.lambda_align, 0.003125);
  EXPECT_DOUBLE_EQ(so101.aux.lambda_rank, 0.0015625);
  EXPECT_EQ(so101.aux.warmup_steps, 3000);
  EXPECT_EQ(so101.aux.decay_start, 4500);
  EXPECT_EQ(so101.accumulation, 8);
  const auto& oft = protocol_preset("libero-oft-general");
  EXPECT_EQ(oft.lr_shape, LrShape::kConstant);
  EXPECT_EQ(oft.aux.decay_start, 10000);
  EXPECT_EQ(oft.aux.decay_end, 20000);
  EXPECT_EQ(oft.steps, 20000);
  EXPECT_EQ(protocol_preset("libero-pi05-general").gpus, 2);
  for (const auto& p : protocol_presets()) {
    EXPECT_NO_THROW(p.aux.validate()) << p.name;
    EXPECT_DOUBLE_EQ(p.aux.lambda_align, 2 * p.aux.lambda_rank) << p.name;
  }
  EXPECT_THROW(protocol_preset("nope"), Error);
}

TEST(Pressure, RatioAndTail) {
  const PressureSample s{.task = 2.0, .align = -0.8, .rank = -0.9, .lambda_align = 0.1, .lambda_rank = 0.05};
  EXPECT_DOUBLE_EQ(pressure_ratio(s), (0.1 * 0.8 + 0.05 * 0.9) / 2.0);
  EXPECT_DOUBLE_EQ(pressure_ratio({.task = 0}), 0.0);
  std::vector<PressureSample> run(10, s);
  run.back().task = 1.0;
  EXPECT_DOUBLE_EQ(tail_pressure(run, 0.1), pressure_ratio(run.back()));
}

TEST(Pressure, CalibrationLandsInBandKeepingTheRatio) {
  // A synthetic short run whose auxiliary losses react to their weight, as a policy would:
  // stronger pressure shrinks |L_align| a little.
  auto short_run = [](const AuxSchedule& s) {
    std::vector<PressureSample> samples;
    for (int step = 0; step < 50; ++step) {
      const double align = -0.9 / (1 + 5 * s.lambda_align);
      samples.push_back({.task = 0.1,
                         .align = align,
                         .rank = -0.95,
                         .lambda_align = s.align_at(step),
                         .lambda_rank = s.rank_at(step)});
    }
    return samples;
  };
  AuxSchedule start;
  start.warmup_steps = 10;
  const auto result = calibrate_pressure(short_run, start);
  ASSERT_TRUE(result.converged);
  const double rho = result.rounds.back().tail_rho;
  EXPECT_GE(rho, 0.03);
  EXPECT_LE(rho, 0.06);
  EXPECT_DOUBLE_EQ(result.schedule.lambda_align / result.schedule.lambda_rank, 2.0);
  EXPECT_GT(result.rounds.size(), 1u);  // the paper's defaults are far from this run's band
}

}  // namespace
}  // namespace fibertune
