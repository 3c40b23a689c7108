#include "eval/expert_policy.h"

#include "core/error.h"

namespace fibertune::eval {

ExpertPolicy::ExpertPolicy(int horizon, sim::ExpertOptions options) : horizon_(horizon), expert_(options) {
  check(horizon >= 1, "expert policy: horizon must be >= 1, got ", horizon);
}

torch::Tensor ExpertPolicy::sample_actions(const eval::Observation& obs) {
  const auto plan = expert_.plan(obs, horizon_);
  torch::Tensor out = torch::empty({horizon_, 6}, torch::kFloat32);
  float* p = out.data_ptr<float>();
  for (int i = 0; i < horizon_; ++i)
    for (int j = 0; j < 6; ++j) p[i * 6 + j] = plan[i][j];
  return out;
}

}  // namespace fibertune::eval
