// AdamW (Loshchilov & Hutter) with decoupled weight decay and global-norm gradient clipping,
// as LeRobot trains pi0.5 (torch.optim.AdamW + clip_grad_norm_; ref: pi05_lerobot.md section 4):
//
//   g      <- g * min(1, max_norm / (||g||_2 + 1e-6))     over all parameters together
//   p      <- p - lr * wd * p
//   m      <- b1 m + (1 - b1) g,   v <- b2 v + (1 - b2) g^2
//   p      <- p - lr * (m / (1 - b1^t)) / (sqrt(v / (1 - b2^t)) + eps)
//
// Moments are float32 whatever the parameter dtype, and the update is computed in float32 and
// rounded once into the parameter, so a bfloat16 model does not lose small updates to the
// moments' rounding. The state is a flat name -> tensor map, saved with safetensors in a
// checkpoint and restored exactly.
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <map>
#include <string>
#include <utility>
#include <vector>

namespace fibertune {

// TOML keys `optim.*`.
struct AdamWOptions {
  double lr = 2.5e-5;           // optim.lr: peak learning rate (the schedule scales it)
  double beta1 = 0.9;           // optim.beta1
  double beta2 = 0.95;          // optim.beta2
  double eps = 1e-8;            // optim.eps
  double weight_decay = 0.01;   // optim.weight_decay (decoupled)
  double grad_clip_norm = 1.0;  // optim.grad_clip_norm: 0 disables clipping
};

class AdamW {
 public:
  // Optimises `parameters` (name, tensor); all must be leaf tensors with requires_grad, on one
  // device, with distinct names. Throws fibertune::Error naming the offending parameter.
  AdamW(std::vector<std::pair<std::string, torch::Tensor>> parameters, AdamWOptions options);

  // The global L2 norm of all gradients (missing gradients count as zero) before clipping;
  // scales them in place so the norm is at most grad_clip_norm. Call after backward (and after
  // gradients are averaged across data-parallel ranks), before step().
  double clip_gradients();
  // One update at learning rate `lr` (the schedule's value for this step). A parameter whose
  // gradient is undefined is left untouched, its moments and step count included.
  void step(double lr);
  void zero_grad();  // sets every gradient to undefined (frees the memory)

  int64_t steps() const { return steps_; }
  const AdamWOptions& options() const { return options_; }
  const std::vector<std::pair<std::string, torch::Tensor>>& parameters() const { return parameters_; }

  // "step" (int64 scalar), "exp_avg.<name>", "exp_avg_sq.<name>" and "param_step.<name>"
  // (float32 moments on the CPU; each parameter's own update count).
  std::map<std::string, torch::Tensor> state() const;
  // Restores state(); throws fibertune::Error listing every missing, unexpected or mis-shaped
  // entry in one message.
  void load_state(const std::map<std::string, torch::Tensor>& state);

 private:
  struct Slot {
    torch::Tensor exp_avg, exp_avg_sq;
    int64_t step = 0;
  };
  std::vector<std::pair<std::string, torch::Tensor>> parameters_;
  std::vector<Slot> slots_;
  AdamWOptions options_;
  int64_t steps_ = 0;
};

}  // namespace fibertune
