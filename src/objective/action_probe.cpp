#include "objective/action_probe.h"

#include "core/error.h"
#include "objective/ridge_filter.h"

#include <cmath>

namespace fibertune {

std::string_view probe_solver_name(ProbeSolver solver) {
  switch (solver) {
    case ProbeSolver::kRecursiveLeastSquares: return "rls";
    case ProbeSolver::kAdam: return "adam";
    case ProbeSolver::kSgd: return "sgd";
  }
  fail("unknown probe solver");
}

ProbeSolver parse_probe_solver(std::string_view name) {
  if (name == "rls") return ProbeSolver::kRecursiveLeastSquares;
  if (name == "adam") return ProbeSolver::kAdam;
  if (name == "sgd") return ProbeSolver::kSgd;
  fail("unknown probe solver '", name, "' (expected rls, adam or sgd)");
}

ActionProbe::ActionProbe(int64_t features, int64_t targets, ActionProbeOptions options, torch::Device device)
    : options_(options), features_(features), targets_(targets) {
  check(features > 0 && targets > 0, "action probe: sizes must be positive (d = ", features, ", k = ", targets, ")");
  check(options.forgetting > 0 && options.forgetting <= 1, "action probe: forgetting must be in (0, 1], got ",
        options.forgetting);
  check(options.ridge > 0, "action probe: ridge must be positive, got ", options.ridge);
  const auto f64 = torch::TensorOptions().dtype(torch::kDouble).device(device);
  weight_ = torch::zeros({targets, features}, f64);
  if (options.solver == ProbeSolver::kRecursiveLeastSquares) {
    s_rr_ = torch::zeros({features, features}, f64);
    s_ar_ = torch::zeros({targets, features}, f64);
  } else if (options.solver == ProbeSolver::kAdam) {
    adam_m_ = torch::zeros({targets, features}, f64);
    adam_v_ = torch::zeros({targets, features}, f64);
  }
}

void ActionProbe::update(const torch::Tensor& pooled_in, const torch::Tensor& targets_in) {
  check(pooled_in.dim() == 2 && pooled_in.size(1) == features_, "action probe: pooled features", " must be [B, ",
        features_, "], got ", pooled_in.sizes());
  check(targets_in.dim() == 2 && targets_in.size(1) == targets_ && targets_in.size(0) == pooled_in.size(0),
        "action probe: targets must be [", pooled_in.size(0), ", ", targets_, "], got ", targets_in.sizes());
  out_dtype_ = pooled_in.scalar_type();
  torch::NoGradGuard no_grad;
  const auto r = pooled_in.detach().to(weight_.options());
  const auto a = targets_in.detach().to(weight_.options());
  const auto residual = torch::mm(r, weight_.t()) - a;  // [B, k], before this update
  const bool rls = options_.solver == ProbeSolver::kRecursiveLeastSquares;
  // The batch's sufficient statistics: squared error, count, then r^T r and a^T r (RLS) or
  // the summed gradient direction (r W^T - a)^T r (Adam / SGD); summed over the ranks.
  std::vector<torch::Tensor> batch = {residual.pow(2).sum().reshape({1}),
                                      torch::full({1}, static_cast<double>(r.size(0)), weight_.options())};
  if (rls) {
    batch.push_back(torch::mm(r.t(), r));
    batch.push_back(torch::mm(a.t(), r));
  } else {
    batch.push_back(torch::mm(residual.t(), r));
  }
  if (reducer_) reducer_(batch);
  const auto count = batch[1] * static_cast<double>(targets_);  // B k over every rank
  last_mse_ = (batch[0] / count).reshape({});
  if (rls) {
    s_rr_.mul_(options_.forgetting).add_(batch[2]);
    s_ar_.mul_(options_.forgetting).add_(batch[3]);
    solve_least_squares();
  } else {
    // d/dW mean_{b,j} (r_b W^T - a_b)_j^2 = 2 / (B k) (r W^T - a)^T r
    gradient_step(batch[2] * (2.0 / count));
  }
  ++updates_;
}

void ActionProbe::gradient_step(const torch::Tensor& grad) {
  if (options_.solver == ProbeSolver::kSgd) {
    weight_.sub_(grad, options_.learning_rate);
    return;
  }
  constexpr double kBeta1 = 0.9, kBeta2 = 0.999, kEps = 1e-8;
  const double t = static_cast<double>(updates_ + 1);
  adam_m_.mul_(kBeta1).add_(grad, 1 - kBeta1);
  adam_v_.mul_(kBeta2).addcmul_(grad, grad, 1 - kBeta2);
  const auto m_hat = adam_m_ / (1 - std::pow(kBeta1, t));
  const auto v_hat = adam_v_ / (1 - std::pow(kBeta2, t));
  weight_.sub_(m_hat / (v_hat.sqrt() + kEps), options_.learning_rate);
}

void ActionProbe::solve_least_squares() {
  // Computed on the device without reading anything back: delta = ridge tr(S_rr) / d, and while
  // S_rr is still zero (no signal yet) W stays 0 (P = 0).
  const auto trace = s_rr_.trace();
  auto regularised = s_rr_.clone();
  regularised.diagonal().add_(trace * (options_.ridge / static_cast<double>(features_)));
  // W^T = (S_rr + delta I)^-1 S_ar^T. Without error checks (which would wait for the device):
  // S_rr + delta I is positive definite whenever tr(S_rr) > 0.
  const auto chol = std::get<0>(torch::linalg_cholesky_ex(regularised, false, false));
  const auto solved = cholesky_solve_unchecked(chol, s_ar_.t()).t();
  weight_ = torch::where(trace > 0, solved, weight_).contiguous();
}

torch::Tensor ActionProbe::weight() const { return weight_.to(out_dtype_); }

std::map<std::string, torch::Tensor> ActionProbe::state() const {
  std::map<std::string, torch::Tensor> out;
  out["probe.weight"] = weight_.cpu();
  out["probe.updates"] = torch::tensor({updates_}, torch::kLong);
  if (s_rr_.defined()) {
    out["probe.s_rr"] = s_rr_.cpu();
    out["probe.s_ar"] = s_ar_.cpu();
  }
  if (adam_m_.defined()) {
    out["probe.adam_m"] = adam_m_.cpu();
    out["probe.adam_v"] = adam_v_.cpu();
  }
  return out;
}

void ActionProbe::load_state(const std::map<std::string, torch::Tensor>& state) {
  auto take = [&](const std::string& name, torch::Tensor& into) {
    const auto it = state.find(name);
    check(it != state.end(), "probe checkpoint: missing tensor '", name, "'");
    check(it->second.sizes() == into.sizes(), "probe checkpoint: tensor '", name, "' has shape ", it->second.sizes(),
          ", expected ", into.sizes());
    torch::NoGradGuard no_grad;
    into.copy_(it->second);
  };
  take("probe.weight", weight_);
  if (s_rr_.defined()) {
    take("probe.s_rr", s_rr_);
    take("probe.s_ar", s_ar_);
  }
  if (adam_m_.defined()) {
    take("probe.adam_m", adam_m_);
    take("probe.adam_v", adam_v_);
  }
  const auto it = state.find("probe.updates");
  check(it != state.end(), "probe checkpoint: missing tensor 'probe.updates'");
  updates_ = it->second.item<int64_t>();
}

}  // namespace fibertune
