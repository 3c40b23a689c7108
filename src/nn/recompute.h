// Activation checkpointing: run a block without keeping its intermediate activations and
// recompute them in the backward pass.
//
// LibTorch 1.13 has no torch::utils::checkpoint in C++, so this is a custom autograd Function
// (the non-reentrant flavour's effect: only the block's inputs are kept). The forward runs `fn`
// under no-grad; the backward reruns `fn` with grad enabled on detached copies of the inputs and
// differentiates the recomputed outputs with respect to the inputs and to `params`, the
// tensors `fn` reads besides its inputs (the block's parameters). `fn` must be deterministic
// (the pi0.5 blocks have no dropout), and every parameter `fn` uses that needs a gradient must
// be listed in `params`, or it silently gets none.
#pragma once

#include <torch/torch.h>

#include <functional>
#include <vector>

namespace fibertune::nn {

using BlockFn = std::function<std::vector<torch::Tensor>(const std::vector<torch::Tensor>& inputs)>;

// fn(inputs), checkpointed when grad mode is on and anything requires grad (otherwise a plain
// call). Outputs are new tensors (not views of the inputs).
std::vector<torch::Tensor> recompute(const BlockFn& fn, const std::vector<torch::Tensor>& inputs,
                                     const std::vector<torch::Tensor>& params);

}  // namespace fibertune::nn
