// The action dimensions a policy predicts as offsets from the state (data/delta_actions.h).
// Torch-free, so that a checkpoint's processor file is checked without LibTorch.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace fibertune {

// Checks that every entry of `dims` is in [0, min(action_dim, state_dim)) and appears once;
// throws fibertune::Error naming `what` (the config key) otherwise.
void check_delta_dims(const std::vector<int64_t>& dims, int64_t action_dim, int64_t state_dim, const std::string& what);

}  // namespace fibertune
