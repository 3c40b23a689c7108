// Joint actions as offsets from the current state, as openpi trains joint-space robots
// (ref: openpi src/openpi/transforms.py DeltaActions / AbsoluteActions; its ALOHA configs mark
// every joint but the grippers): for each listed action dimension j,
//
//   delta[i, j] = action[t + i, j] - state[t, j]      (i = 0 .. H-1, the chunk of frame t)
//
// and the policy's output is turned back by adding the state it was given. Dimensions not
// listed (a gripper command) stay absolute. A policy that predicts offsets needs the state
// only coarsely; one that predicts absolute targets must read it exactly (pi0.5 reads it as
// digits in its prompt). Datasets keep absolute actions; the statistics the actions are
// normalised with are those of the offsets (openpi computes its norm stats after the delta
// transform).
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <string>
#include <vector>

#include "data/delta_dims.h"
#include "data/frame_source.h"
#include "data/normalize.h"

namespace fibertune {

// actions [..., H, Da] (or [..., Da]) minus state [..., Ds] in the listed dimensions.
torch::Tensor to_delta_actions(const torch::Tensor& actions, const torch::Tensor& state,
                               const std::vector<int64_t>& dims);
// The inverse: deltas plus the state in the listed dimensions.
torch::Tensor to_absolute_actions(const torch::Tensor& deltas, const torch::Tensor& state,
                                  const std::vector<int64_t>& dims);

// Statistics (stats.h) of the offsets over every frame of `episodes` (empty: all) and every
// action of its `horizon`-step chunk that lies inside the episode (padded repeats excluded).
FeatureStats delta_action_stats(const FrameSource& source, const std::vector<int64_t>& episodes,
                                const std::string& state_key, const std::string& action_key, int64_t horizon,
                                const std::vector<int64_t>& dims);

}  // namespace fibertune
