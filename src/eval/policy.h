// eval::Policy, the environment side of the Policy seam (DESIGN.md), as the evaluation runner
// sees it: given an observation, a chunk of future actions in the environment's units (a
// trained network, models/policy.h PolicyModel, gets here through eval::ModelPolicy). The runner executes the first n of them and asks again (action chunking
// with replanning every n steps, as pi0.5 and OpenVLA-OFT are deployed).
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <string>

#include "eval/env.h"

namespace fibertune::eval {

class Policy {
 public:
  virtual ~Policy() = default;
  virtual std::string name() const = 0;
  // Called before each episode with its seed (a scripted policy draws its timing from it; a
  // learned one may seed its sampler).
  virtual void reset(uint64_t episode_seed) = 0;
  // Actions for the steps starting at obs.step: [horizon, action_dim] float32, in the
  // environment's action units. Throws fibertune::Error on an observation it cannot use.
  virtual torch::Tensor sample_actions(const eval::Observation& obs) = 0;
  // Whether the policy looks at camera images (the runner skips rendering otherwise).
  virtual bool needs_images() const { return true; }
};

}  // namespace fibertune::eval
