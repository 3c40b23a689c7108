// Auxiliary-coefficient schedules and the paper's per-setting protocols (Table B.4).
//
// The effective coefficients at optimiser step s are lambda * factor(s), with
//   factor(s) = warmup(s) * decay(s)
//   warmup(s) = min(1, s / warmup_steps)                       (from 0, linear)
//   decay(s)  = 1                                  for s <= decay_start
//             = 1 - (1 - decay_to) * shape(u)      for decay_start < s < decay_end
//             = decay_to                           for s >= decay_end
// with u = (s - decay_start) / (decay_end - decay_start) and shape(u) = u (linear, the
// default: the paper says only "decay to 0.5x between 3k and 6k") or (1 - cos(pi u)) / 2
// (cosine, flat at both ends).
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

namespace fibertune {

enum class DecayShape { kLinear, kCosine };

struct AuxSchedule {
  double lambda_align = 0.0125;
  double lambda_rank = 0.00625;
  int64_t warmup_steps = 1000;
  int64_t decay_start = 3000;
  int64_t decay_end = 6000;
  double decay_to = 0.5;
  DecayShape shape = DecayShape::kLinear;

  double factor(int64_t step) const;
  double align_at(int64_t step) const { return lambda_align * factor(step); }
  double rank_at(int64_t step) const { return lambda_rank * factor(step); }
  void validate() const;  // throws on negative or inconsistent fields
};

enum class LrShape { kCosine, kConstant };

// One row of paper Table B.4: the controlled protocol of a setting.
struct ProtocolPreset {
  std::string name;         // e.g. "calvin-pi05-adapted"
  std::string description;  // the row as the paper states it
  int64_t batch_size;       // per device
  int64_t accumulation;
  int64_t gpus;
  int64_t steps;
  double lr_peak;
  double lr_final;  // cosine floor; equals lr_peak for constant schedules
  int64_t lr_warmup_steps;
  LrShape lr_shape;
  AuxSchedule aux;
};

const std::vector<ProtocolPreset>& protocol_presets();
const ProtocolPreset& protocol_preset(std::string_view name);  // throws listing the names

std::string_view decay_shape_name(DecayShape shape);
DecayShape parse_decay_shape(std::string_view name);

}  // namespace fibertune
