// The online action probe (Section 3.2, Appendix A.4): a no-bias linear map W [k, d] from the
// detached pooled visual tokens r = mean_t R [B, d] to the probe target A [B, k] (the local
// first-step continuous action). It is updated on every micro-batch before the filter is
// formed and never receives gradient from the policy losses.
//
// Solvers:
//  - kRecursiveLeastSquares (default): exponentially weighted least squares. Keeps the EW
//    sufficient statistics S_rr = sum beta^age r r^T [d, d] and S_ar = sum beta^age a r^T
//    [k, d] in float64 and solves W = S_ar (S_rr + delta I)^-1 by Cholesky after each update,
//    with delta = ridge * tr(S_rr) / d (scale-free). This is the ridge estimator whose limit
//    Appendix A.4 describes: with beta -> 1 and ridge -> 0 it converges to the population
//    probe W_0^* = J_0. It needs no learning rate and tracks the drifting representation with
//    a window of ~1 / (1 - beta) micro-batches. Cost per update O(B d^2 + d^3 / 3), about
//    3 GFLOP at d = 2048 (a few ms on a GPU), small next to a VLA step.
//  - kAdam / kSgd: one optimiser step on the probe's MSE (mean over B and k) per micro-batch,
//    with the analytic gradient; O(B d k) per update, but the probe lags the representation
//    and needs a learning rate. Adam uses betas (0.9, 0.999) and eps 1e-8.
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <functional>
#include <map>
#include <string>
#include <string_view>
#include <vector>

namespace fibertune {

enum class ProbeSolver { kRecursiveLeastSquares, kAdam, kSgd };

// Sums tensors over the data-parallel ranks, in place (train/distributed.h ProcessGroup::sum).
using StatisticsReducer = std::function<void(std::vector<torch::Tensor>&)>;

std::string_view probe_solver_name(ProbeSolver solver);  // "rls", "adam", "sgd"
ProbeSolver parse_probe_solver(std::string_view name);

struct ActionProbeOptions {
  ProbeSolver solver = ProbeSolver::kRecursiveLeastSquares;
  double forgetting = 0.99;     // RLS: beta, per micro-batch (window ~100 micro-batches)
  double ridge = 1e-3;          // RLS: delta = ridge * tr(S_rr) / d
  double learning_rate = 1e-3;  // Adam / SGD
};

class ActionProbe {
 public:
  ActionProbe(int64_t features, int64_t targets, ActionProbeOptions options = {}, torch::Device device = torch::kCPU);

  // One update from pooled features [B, d] and targets [B, k]; inputs are detached here.
  void update(const torch::Tensor& pooled, const torch::Tensor& targets);

  // With several data-parallel ranks: every update first sums its batch statistics over them
  // (RLS: r^T r and a^T r; Adam / SGD: the gradient; the MSE's squared error and count), so
  // every rank holds the probe of the global micro-batch and forms the same filter: two ranks
  // of B samples update exactly as one rank of 2B (Section 3.2's one filter per step).
  void set_reducer(StatisticsReducer reducer) { reducer_ = std::move(reducer); }

  // W [k, d] in float32 (or the dtype of the last update's features); zeros before data.
  torch::Tensor weight() const;

  // The probe's MSE on the last batch, measured before that batch's update (a held-out
  // estimate of how well the probe tracks the action): a 0-dim float64 tensor on the probe's
  // device (undefined before the first update), read by the caller when it logs, so an update
  // never waits for the device.
  const torch::Tensor& last_mse() const { return last_mse_; }
  int64_t updates() const { return updates_; }

  // Named state for checkpoints ("probe.weight", "probe.s_rr", ...); load_state restores it
  // exactly, so a resumed run continues with bit-identical probe updates.
  std::map<std::string, torch::Tensor> state() const;
  void load_state(const std::map<std::string, torch::Tensor>& state);

  const ActionProbeOptions& options() const { return options_; }

 private:
  void solve_least_squares();
  void gradient_step(const torch::Tensor& grad);

  ActionProbeOptions options_;
  int64_t features_, targets_;
  torch::Tensor weight_;  // [k, d], float64 master copy
  torch::Tensor s_rr_;    // [d, d] float64 (RLS)
  torch::Tensor s_ar_;    // [k, d] float64 (RLS)
  torch::Tensor adam_m_;  // [k, d] float64 first moment (Adam)
  torch::Tensor adam_v_;  // [k, d] float64 second moment (Adam)
  torch::ScalarType out_dtype_ = torch::kFloat;
  torch::Tensor last_mse_;
  int64_t updates_ = 0;
  StatisticsReducer reducer_;
};

}  // namespace fibertune
