// The scripted expert (sim/expert.h) behind the Policy seam, so the same runner that evaluates
// learned policies measures the benchmark's ceiling.
#pragma once

#include "eval/policy.h"
#include "sim/expert.h"

namespace fibertune::eval {

class ExpertPolicy : public Policy {
 public:
  explicit ExpertPolicy(int horizon = 10, sim::ExpertOptions options = {});
  std::string name() const override { return "expert"; }
  void reset(uint64_t episode_seed) override { expert_.reset(episode_seed); }
  // [horizon, 6] joint targets from the expert's plan (reads obs.privileged).
  torch::Tensor sample_actions(const eval::Observation& obs) override;
  bool needs_images() const override { return false; }

 private:
  int horizon_;
  sim::ScriptedExpert expert_;
};

}  // namespace fibertune::eval
