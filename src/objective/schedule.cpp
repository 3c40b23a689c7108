#include "objective/schedule.h"

#include <algorithm>
#include <cmath>
#include <numbers>

#include "core/error.h"

namespace fibertune {

double AuxSchedule::factor(int64_t step) const {
  const double s = static_cast<double>(std::max<int64_t>(step, 0));
  const double warmup = warmup_steps > 0 ? std::min(1.0, s / static_cast<double>(warmup_steps)) : 1.0;
  double decay = 1.0;
  if (step >= decay_end) {
    decay = decay_to;
  } else if (step > decay_start) {
    const double u = (s - static_cast<double>(decay_start)) / static_cast<double>(decay_end - decay_start);
    const double shaped = shape == DecayShape::kLinear ? u : 0.5 * (1.0 - std::cos(std::numbers::pi * u));
    decay = 1.0 - (1.0 - decay_to) * shaped;
  }
  return warmup * decay;
}

void AuxSchedule::validate() const {
  check(lambda_align >= 0 && lambda_rank >= 0, "aux schedule: coefficients must be >= 0 (align ", lambda_align,
        ", rank ", lambda_rank, ")");
  check(warmup_steps >= 0, "aux schedule: warmup_steps must be >= 0, got ", warmup_steps);
  check(decay_end > decay_start && decay_start >= 0, "aux schedule: need 0 <= decay_start < decay_end, got ",
        decay_start, " and ", decay_end);
  check(decay_to >= 0 && decay_to <= 1, "aux schedule: decay_to must be in [0, 1], got ", decay_to);
}

const std::vector<ProtocolPreset>& protocol_presets() {
  // ref: paper Table B.4 (Appendix B.5), one entry per row.
  const AuxSchedule sim{};  // 0.0125 / 0.00625; 1k aux warmup; decay 3k-6k to 0.5
  AuxSchedule oft = sim;    // decay 10k-20k to 0.5
  oft.decay_start = 10000;
  oft.decay_end = 20000;
  AuxSchedule so101{
      .lambda_align = 0.003125, .lambda_rank = 0.0015625, .warmup_steps = 3000, .decay_start = 4500, .decay_end = 6000};
  static const std::vector<ProtocolPreset> kPresets = {
      {"calvin-pi05-general", "CALVIN ABC->D, pi0.5 from lerobot/pi05_base", 8, 4, 1, 6000, 2.5e-5, 2.5e-6, 1000,
       LrShape::kCosine, sim},
      {"calvin-pi05-adapted", "CALVIN ABC->D, pi0.5 from RLinf/RLinf-Pi05-CALVIN-ABC-D-SFT", 8, 4, 1, 6000, 2.5e-5,
       2.5e-6, 1000, LrShape::kCosine, sim},
      {"libero-pi05-general", "LIBERO, pi0.5 from lerobot/pi05_base", 8, 4, 2, 6000, 5e-5, 5e-6, 1000, LrShape::kCosine,
       sim},
      {"libero-pi05-adapted", "LIBERO, pi0.5 from lerobot/pi05_libero", 8, 4, 1, 6000, 2.5e-5, 2.5e-6, 1000,
       LrShape::kCosine, sim},
      {"libero-oft-general", "LIBERO, OpenVLA-OFT from openvla/openvla-7b", 8, 1, 1, 20000, 1e-4, 1e-4, 1000,
       LrShape::kConstant, oft},
      // The paper's adapted OFT run stops at 15k steps, inside the 10k-20k decay window.
      {"libero-oft-adapted", "LIBERO, OpenVLA-OFT from the OFT LIBERO checkpoint", 8, 1, 1, 15000, 1e-4, 1e-4, 1000,
       LrShape::kConstant, oft},
      {"so101-pi05", "SO-101 pick-place, pi0.5 from lerobot/pi05_base (90 demonstrations)", 8, 8, 1, 6000, 5e-5, 5e-6,
       1000, LrShape::kCosine, so101},
  };
  return kPresets;
}

const ProtocolPreset& protocol_preset(std::string_view name) {
  std::string names;
  for (const auto& p : protocol_presets()) {
    if (p.name == name) return p;
    names += (names.empty() ? "" : ", ") + p.name;
  }
  fail("unknown protocol preset '", name, "' (expected one of: ", names, ")");
}

std::string_view decay_shape_name(DecayShape shape) { return shape == DecayShape::kLinear ? "linear" : "cosine"; }

DecayShape parse_decay_shape(std::string_view name) {
  if (name == "linear") return DecayShape::kLinear;
  if (name == "cosine") return DecayShape::kCosine;
  fail("unknown decay shape '", name, "' (expected linear or cosine)");
}

}  // namespace fibertune
