#include "objective/action_probe.h"

#include "core/error.h"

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

ActionProbe::ActionProbe(int64_t features, int64_t targets, ActionProbeOptions options,
                         torch::Device device)
    : options_(options), features_(features), targets_(targets) {
  check(features > 0 && targets > 0, "action probe: sizes must be positive (d = ", features,
        ", k = ", targets, ")");
  check(options.forgetting > 0 && options.forgetting <= 1,
        "action probe: forgetting must be in (0, 1], got ", options.forgetting);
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
  check(pooled_in.dim() == 2 && pooled_in.size(1) == features_, "action probe: pooled features",
        " must be [B, ", features_, "], got ", pooled_in.sizes());
  check(targets_in.dim() == 2 && targets_in.size(1) == targets_ &&
            targets_in.size(0) == pooled_in.size(0),
        "action probe: targets must be [", pooled_in.size(0), ", ", targets_, "], got ",
        targets_in.sizes());
  out_dtype_ = pooled_in.scalar_type();
  torch::NoGradGuard no_grad;
  const auto r = pooled_in.detach().to(weight_.options());
  const auto a = targets_in.detach().to(weight_.options());
  last_mse_ = (torch::mm(r, weight_.t()) - a).pow(2).mean().item<double>();
  if (options_.solver == ProbeSolver::kRecursiveLeastSquares) {
    s_rr_.mul_(options_.forgetting).addmm_(r.t(), r);
    s_ar_.mul_(options_.forgetting).addmm_(a.t(), r);
    solve_least_squares();
  } else {
    gradient_step(r, a);
  }
  ++updates_;
}

void ActionProbe::gradient_step(const torch::Tensor& r, const torch::Tensor& a) {
  // d/dW mean_{b,j} (r_b W^T - a_b)_j^2 = 2 / (B k) (r W^T - a)^T r
  const double scale = 2.0 / static_cast<double>(r.size(0) * targets_);
  const auto grad = torch::mm((torch::mm(r, weight_.t()) - a).t(), r) * scale;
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
  const double trace = s_rr_.trace().item<double>();
  if (trace <= 0) return;  // no signal yet: keep W = 0 (P = 0)
  const double delta = options_.ridge * trace / static_cast<double>(features_);
  auto regularised = s_rr_.clone();
  regularised.diagonal().add_(delta);
  // W^T = (S_rr + delta I)^-1 S_ar^T
  const auto chol = torch::linalg_cholesky(regularised);
  weight_ = torch::cholesky_solve(s_ar_.t(), chol).t().contiguous();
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
    check(it->second.sizes() == into.sizes(), "probe checkpoint: tensor '", name, "' has shape ",
          it->second.sizes(), ", expected ", into.sizes());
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
