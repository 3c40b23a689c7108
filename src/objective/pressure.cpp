#include "objective/pressure.h"

#include <cmath>

#include "core/error.h"
#include "core/log.h"

namespace fibertune {

double pressure_ratio(const PressureSample& s) {
  if (!(s.task > 0)) return 0;
  return (s.lambda_align * std::abs(s.align) + s.lambda_rank * std::abs(s.rank)) / s.task;
}

double tail_pressure(const std::vector<PressureSample>& samples, double tail_fraction) {
  check(!samples.empty(), "pressure calibration: the short run produced no steps");
  check(tail_fraction > 0 && tail_fraction <= 1, "tail fraction must be in (0, 1], got ", tail_fraction);
  const size_t count = std::max<size_t>(1, static_cast<size_t>(std::ceil(tail_fraction * samples.size())));
  double sum = 0;
  for (size_t i = samples.size() - count; i < samples.size(); ++i) sum += pressure_ratio(samples[i]);
  return sum / static_cast<double>(count);
}

CalibrationResult calibrate_pressure(const std::function<std::vector<PressureSample>(const AuxSchedule&)>& short_run,
                                     AuxSchedule start, const CalibrationOptions& options) {
  check(options.band_low > 0 && options.band_high > options.band_low,
        "pressure calibration: need 0 < band_low < band_high, got ", options.band_low, " and ", options.band_high);
  check(start.lambda_align + start.lambda_rank > 0,
        "pressure calibration: both coefficients are zero, nothing to scale");
  const double centre = 0.5 * (options.band_low + options.band_high);
  CalibrationResult result{start, {}, false};
  for (int round = 0; round < options.max_rounds; ++round) {
    const double rho = tail_pressure(short_run(result.schedule), options.tail_fraction);
    result.rounds.push_back({result.schedule.lambda_align, result.schedule.lambda_rank, rho});
    log_info("pressure calibration round ", round + 1, ": lambda_align ", result.schedule.lambda_align,
             ", lambda_rank ", result.schedule.lambda_rank, ", tail rho_aux ", rho);
    if (rho >= options.band_low && rho <= options.band_high) {
      result.converged = true;
      return result;
    }
    check(rho > 0, "pressure calibration: tail rho_aux is 0 (no auxiliary loss or task loss <= 0)");
    const double scale = centre / rho;
    result.schedule.lambda_align *= scale;
    result.schedule.lambda_rank *= scale;
  }
  return result;
}

}  // namespace fibertune
