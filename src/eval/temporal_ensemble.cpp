#include "eval/temporal_ensemble.h"

#include <cmath>

#include "core/error.h"

namespace fibertune::eval {

TemporalEnsemble::TemporalEnsemble(int64_t action_dim, double coeff) : action_dim_(action_dim), coeff_(coeff) {
  check(action_dim >= 1, "temporal ensemble: action_dim must be >= 1, got ", action_dim);
  check(std::isfinite(coeff), "temporal ensemble: coefficient must be finite");
}

void TemporalEnsemble::reset() { chunks_.clear(); }

void TemporalEnsemble::add(int64_t step, std::span<const float> chunk, int64_t horizon) {
  check(horizon >= 1 && static_cast<int64_t>(chunk.size()) == horizon * action_dim_, "temporal ensemble: chunk of ",
        chunk.size(), " values, expected ", horizon, " x ", action_dim_);
  check(chunks_.empty() || step >= chunks_.back().start, "temporal ensemble: chunk at step ", step,
        " after one at step ", chunks_.back().start);
  chunks_.push_back({step, horizon, std::vector<float>(chunk.begin(), chunk.end())});
}

std::vector<float> TemporalEnsemble::action(int64_t step) {
  while (!chunks_.empty() && chunks_.front().start + chunks_.front().horizon <= step) chunks_.pop_front();
  std::vector<double> sum(static_cast<size_t>(action_dim_), 0.0);
  double total = 0.0;
  int64_t i = 0;  // age rank among the chunks covering `step`, 0 the oldest
  for (const auto& c : chunks_) {
    if (step < c.start) break;
    if (step >= c.start + c.horizon) continue;
    const double w = std::exp(-coeff_ * static_cast<double>(i++));
    const float* row = c.values.data() + (step - c.start) * action_dim_;
    for (int64_t d = 0; d < action_dim_; ++d) sum[static_cast<size_t>(d)] += w * row[d];
    total += w;
  }
  check(i > 0, "temporal ensemble: no stored chunk covers step ", step);
  std::vector<float> out(sum.size());
  for (size_t d = 0; d < sum.size(); ++d) out[d] = static_cast<float>(sum[d] / total);
  return out;
}

}  // namespace fibertune::eval
