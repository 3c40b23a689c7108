// AdamW (Loshchilov & Hutter) with decoupled weight decay and global-norm gradient clipping,
// as LeRobot trains pi0.5 (torch.optim.AdamW + clip_grad_norm_; ref: pi05_lerobot.md section 4):
//
//   g      <- g * min(1, max_norm / (||g||_2 + 1e-6))     over all parameters together
//   p      <- p - lr * wd * p
//   m      <- b1 m + (1 - b1) g,   v <- b2 v + (1 - b2) g^2
//   p      <- p - lr * (m / (1 - b1^t)) / (sqrt(v / (1 - b2^t)) + eps)
//
// Moments are float32 whatever the parameter dtype (float64 for a float64 parameter, so a
// float64 run matches torch::optim::AdamW to rounding), and the update is computed in float32
// and rounded once into the parameter, so a bfloat16 model does not lose small updates to the
// moments' rounding (a change below half a bfloat16 ulp of the parameter itself is still lost:
// there is no float32 master copy). The state is a flat name -> tensor map, saved with
// safetensors in a checkpoint and restored exactly.
//
// Speed: on contiguous CPU tensors one fused pass per parameter reads p, g, m, v once and
// writes p, m, v once (torch::optim::AdamW makes ~10 passes and two temporaries); elsewhere
// (CUDA, strided tensors) batched at::_foreach_* ops over chunks of same-dtype parameters, with
// one float32 temporary per parameter of a chunk (no fused CUDA kernel: LibTorch 1.13 has none,
// and 2.x's _fused_adamw_ wants one dtype for parameters and moments). `fibertune model
// bench-optim` compares them with torch::optim::AdamW.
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

// Which implementation runs step() (the math is the same; results agree to rounding). kAuto:
// the fused CPU pass where a parameter and its gradient are contiguous CPU tensors, the batched
// foreach ops elsewhere. kFused falls back to foreach where it cannot apply. The explicit
// choices exist for the tests and the benchmark.
enum class AdamWKernel { kAuto, kFused, kForeach };

class AdamW {
 public:
  // Optimises `parameters` (name, tensor); all must be defined floating-point leaf tensors with
  // requires_grad, on one device, with distinct names, each tensor listed once. Throws
  // fibertune::Error naming the offending parameter or the option (optim.*) out of range.
  AdamW(std::vector<std::pair<std::string, torch::Tensor>> parameters, AdamWOptions options,
        AdamWKernel kernel = AdamWKernel::kAuto);

  // The global L2 norm of all gradients (missing gradients count as zero) before clipping, a
  // 0-dim tensor on the parameters' device; the next step() uses the gradients scaled by
  // max_norm / (norm + 1e-6) when that is below 1, so their norm is at most grad_clip_norm
  // (ref: torch.nn.utils.clip_grad_norm_). On the CPU the gradient tensors are not rewritten:
  // step() applies the coefficient as it reads them, which saves a read-write pass over every
  // gradient (reading one in between gives the unclipped value). On a GPU the gradients are
  // multiplied by the clamped coefficient in place, as clip_grad_norm_ does, so that nothing
  // waits for the device. zero_grad() and load_state() drop a pending coefficient; calling this
  // again recomputes it. With grad_clip_norm 0 it only measures. Call after backward (and after
  // gradients are averaged across data-parallel ranks), right before step(). Throws
  // fibertune::Error if a gradient's shape or device differs from its parameter's.
  torch::Tensor clip_gradients();
  // The clipping coefficient the next step() applies (1 when none is pending).
  double pending_grad_scale() const { return grad_scale_; }
  // One update at learning rate `lr` (the schedule's value for this step). A parameter whose
  // gradient is undefined is left untouched, its moments and step count included. Throws
  // fibertune::Error on a negative or non-finite lr or a gradient of the wrong shape / device.
  void step(double lr);
  void zero_grad();  // sets every gradient to undefined (frees the memory)

  int64_t steps() const { return steps_; }
  const AdamWOptions& options() const { return options_; }
  const std::vector<std::pair<std::string, torch::Tensor>>& parameters() const { return parameters_; }

  // "step" (int64 scalar), "exp_avg.<name>", "exp_avg_sq.<name>" and "param_step.<name>"
  // (float32 moments on the CPU, copies that later steps do not change; each parameter's own
  // update count, an int64 scalar). A parameter never updated has zero moments.
  std::map<std::string, torch::Tensor> state() const;
  // Restores state() exactly (moments are converted to the moment dtype and moved to the
  // parameters' device); throws fibertune::Error listing every missing, unexpected, mis-shaped
  // or mistyped entry in one message, and then changes nothing.
  void load_state(const std::map<std::string, torch::Tensor>& state);

 private:
  struct Slot {
    torch::Tensor exp_avg, exp_avg_sq;  // allocated at the parameter's first update
    int64_t step = 0;
  };
  std::vector<std::pair<std::string, torch::Tensor>> parameters_;
  std::vector<Slot> slots_;
  AdamWOptions options_;
  AdamWKernel kernel_;
  int64_t steps_ = 0;
  double grad_scale_ = 1.0;  // from clip_gradients(), applied and reset by step()
};

}  // namespace fibertune
