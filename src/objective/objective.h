// The FiberTune objective (Eq. 8): L = L_task + lambda_align L_align + lambda_rank L_rank,
// with the auxiliary terms acting on the hooked visual tokens R [B, T, d] of one camera.
//
// Per micro-batch, Objective::compute
//   1. updates the online probe on the detached pooled tokens mean_t R and the probe target
//      A [B, k] (only for variants that filter),
//   2. forms the ridge filter from the updated probe (a constant for this step),
//   3. computes the active terms on R_pf = R (I - P) (or on R for the full-token variants),
//      with gradients flowing to R through the fixed filter and the frozen adapter,
//   4. weights them with the scheduled coefficients of this optimiser step.
// The baseline variant adds nothing to the graph. Inference never calls any of this.
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <map>
#include <optional>
#include <string>

#include "objective/action_probe.h"
#include "objective/adapter.h"
#include "objective/ridge_filter.h"
#include "objective/schedule.h"
#include "objective/variant.h"

namespace fibertune {

struct ObjectiveOptions {
  Variant variant = Variant::kFiberTune;
  double eta = kDefaultRidgeEta;  // ridge of the filter (Eq. 5)
  int64_t adapter_hidden = 2048;  // width h of g
  uint64_t adapter_seed = 0;
  ActionProbeOptions probe;
  AuxSchedule schedule;
};

// The auxiliary losses of one micro-batch (0-dim tensors; undefined when inactive).
struct AuxLosses {
  torch::Tensor residual;  // the tokens the terms act on: R_pf, or R for full-token variants
  torch::Tensor align;     // L_align (Eq. 6)
  torch::Tensor rank;      // L_rank = -H_shape (Eq. 7)
};

// The stateless core: the active terms of `spec` for explicit inputs. `filter` may be null
// only when the spec does not filter; `prepared_teacher` (see prepare_teacher) and `adapter`
// are used only when the spec aligns.
AuxLosses aux_losses(const torch::Tensor& tokens, const torch::Tensor& prepared_teacher, const RidgeFilter* filter,
                     FixedAdapterImpl* adapter, const VariantSpec& spec);

struct AuxTerms {
  AuxLosses losses;
  torch::Tensor weighted;   // lambda_align(s) L_align + lambda_rank(s) L_rank; undefined for baseline
  double lambda_align = 0;  // effective coefficients at this step
  double lambda_rank = 0;
  // Metrics: detached 0-dim tensors on the tokens' device, undefined when this variant does
  // not compute the quantity. Computing them never waits for the device; the trainer reads them
  // when it logs.
  torch::Tensor h_shape;         // H_shape of the residual
  torch::Tensor removed_energy;  // ||R P||^2 / ||R||^2: share removed by the filter
  torch::Tensor probe_mse;       // probe MSE on this batch before its update (float64)
};

class Objective {
 public:
  Objective(const ObjectiveOptions& options, int64_t token_dim, int64_t teacher_dim, int64_t action_dim,
            torch::Device device = torch::kCPU);

  // tokens [B, T, d] (with grad; half precision is promoted to float32 here), teacher
  // [B, T_t, d_t] (paired to T with pair_teacher_tokens), probe target [B, k], optimiser step.
  AuxTerms compute(const torch::Tensor& tokens, const torch::Tensor& teacher, const torch::Tensor& probe_target,
                   int64_t step);

  // rho_aux of computed terms against the task loss (Appendix B.5): a detached 0-dim tensor,
  // 0 for the baseline or a task loss that is not positive.
  static torch::Tensor pressure(const AuxTerms& terms, const torch::Tensor& task_loss);

  const ObjectiveOptions& options() const { return options_; }
  const VariantSpec& spec() const { return spec_; }
  FixedAdapter& adapter() { return adapter_; }
  ActionProbe* probe() { return probe_ ? &*probe_ : nullptr; }

  // Checkpoint state: the probe's ("probe.*") and the adapter's ("adapter.*") tensors.
  std::map<std::string, torch::Tensor> state() const;
  void load_state(const std::map<std::string, torch::Tensor>& state);

 private:
  ObjectiveOptions options_;
  VariantSpec spec_;
  int64_t token_dim_, teacher_dim_, action_dim_;
  FixedAdapter adapter_{nullptr};
  std::optional<ActionProbe> probe_;
};

}  // namespace fibertune
