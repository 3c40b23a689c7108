// The auxiliary pressure ratio (Appendix B.5)
//   rho_aux = (lambda_align |L_align| + lambda_rank |L_rank|) / L_task
// and an opt-in calibration of the coefficients. The paper picks the coefficients by hand from
// short runs so that the tail rho_aux lands at ~3-6% and leaves automatic balancing to future
// work; calibrate_pressure automates that procedure: it runs a short run, measures the tail
// rho_aux, rescales both coefficients (keeping their ratio) towards the band's centre, and
// repeats until the tail lands inside the band.
#pragma once

#include <cstdint>
#include <functional>
#include <vector>

#include "objective/schedule.h"

namespace fibertune {

// One optimiser step's losses and the effective (scheduled) coefficients used at that step.
struct PressureSample {
  double task = 0;
  double align = 0;
  double rank = 0;
  double lambda_align = 0;
  double lambda_rank = 0;
};

// rho_aux of one step; 0 when the task loss is not positive.
double pressure_ratio(const PressureSample& s);

// Mean rho_aux over the last `tail_fraction` of the samples (at least one sample).
double tail_pressure(const std::vector<PressureSample>& samples, double tail_fraction);

struct CalibrationOptions {
  double band_low = 0.03;
  double band_high = 0.06;
  double tail_fraction = 0.2;
  int max_rounds = 5;
};

struct CalibrationRound {
  double lambda_align, lambda_rank, tail_rho;
};

struct CalibrationResult {
  AuxSchedule schedule;  // the input schedule with calibrated coefficients
  std::vector<CalibrationRound> rounds;
  bool converged = false;  // the last round's tail rho_aux lies inside the band
};

// `short_run(schedule)` trains briefly with the given schedule and returns one sample per
// step. The coefficients keep their ratio; the scale after each round is
// centre / tail_rho times the previous one (rho_aux is linear in the coefficients when the
// losses do not react to them, and iteration absorbs the reaction).
CalibrationResult calibrate_pressure(const std::function<std::vector<PressureSample>(const AuxSchedule&)>& short_run,
                                     AuxSchedule start, const CalibrationOptions& options = {});

}  // namespace fibertune
