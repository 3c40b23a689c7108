#include "train/adamw.h"

#include <ATen/Parallel.h>
#include <c10/util/BFloat16.h>
#include <c10/util/Half.h>

#include <cmath>
#include <map>
#include <optional>
#include <set>
#include <unordered_set>

#include "core/error.h"

namespace fibertune {
namespace {

// Elements per parallel task of the fused pass: below this a tensor runs on the calling thread
// (a pass over 16K floats takes a few microseconds, about what waking a worker costs).
constexpr int64_t kFusedGrain = int64_t{1} << 14;
// Elements per foreach chunk: bounds the float32 temporaries of one chunk (256 MiB) however
// large the model, while keeping the number of batched launches small.
constexpr int64_t kForeachChunkElements = int64_t{1} << 26;

// float64 parameters keep float64 moments (so a float64 run is torch's to rounding); all
// others float32.
torch::ScalarType moment_dtype(torch::ScalarType param) {
  return param == torch::kDouble ? torch::kDouble : torch::kFloat;
}

std::string dtype_name(torch::ScalarType t) {
  switch (t) {
    case torch::kFloat: return "float32";
    case torch::kDouble: return "float64";
    case torch::kBFloat16: return "bfloat16";
    case torch::kHalf: return "float16";
    case torch::kLong: return "int64";
    case torch::kInt: return "int32";
    default: return c10::toString(t);
  }
}

std::string describe(const torch::Tensor& t) { return detail::concat(dtype_name(t.scalar_type()), " ", t.sizes()); }

// The per-step constants of one parameter, in the order torch::optim::AdamW applies them.
struct StepScalars {
  double decay;  // 1 - lr * wd
  double beta1, one_minus_beta1, beta2, one_minus_beta2;
  double bc2_sqrt;  // sqrt(1 - beta2^t)
  double eps;
  double neg_step;    // -lr / (1 - beta1^t)
  double grad_scale;  // the clipping coefficient (1: none)
};

// x86-64 builds target the baseline ISA (SSE2); the fused loop is also compiled for AVX2 and
// picked at load time where the processor has it (GCC function multi-versioning). AVX2 alone
// brings no FMA, so both versions round alike.
#if defined(__x86_64__) && defined(__linux__) && defined(__GNUC__) && !defined(__clang__)
#define FIBERTUNE_FUSED_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define FIBERTUNE_FUSED_CLONES
#endif

// One pass over elements [begin, end) of a contiguous parameter: reads p, g, m, v once,
// writes p, m, v once. The arithmetic is O (float for float32 / bfloat16 / float16
// parameters, double for float64) and follows the operation order of torch::optim::AdamW
// (ref: torch/csrc/api/src/optim/adamw.cpp):
//   p.mul_(1 - lr wd); m.mul_(b1).add_(g, 1 - b1); v.mul_(b2).addcmul_(g, g, 1 - b2);
//   denom = v.sqrt() / sqrt(bc2) + eps; p.addcdiv_(m, denom, -lr / bc1)
// so the result is rounded to P once. The clipping coefficient multiplies g as it is read, as
// clip_grad_norm_'s in-place g.mul_(coef) would (the same rounding for float32 / float64).
template <typename P, typename G, typename O>
FIBERTUNE_FUSED_CLONES void fused_range(P* __restrict p, const G* __restrict g, O* __restrict m, O* __restrict v,
                                        int64_t begin, int64_t end, const StepScalars& s) {
  const O decay = static_cast<O>(s.decay), b1 = static_cast<O>(s.beta1), omb1 = static_cast<O>(s.one_minus_beta1),
          b2 = static_cast<O>(s.beta2), omb2 = static_cast<O>(s.one_minus_beta2), bc2 = static_cast<O>(s.bc2_sqrt),
          eps = static_cast<O>(s.eps), ns = static_cast<O>(s.neg_step), gs = static_cast<O>(s.grad_scale);
  for (int64_t i = begin; i < end; ++i) {
    const O gi = static_cast<O>(g[i]) * gs;
    const O mi = m[i] * b1 + omb1 * gi;
    const O vi = v[i] * b2 + omb2 * gi * gi;
    const O denom = std::sqrt(vi) / bc2 + eps;
    const O pi = static_cast<O>(p[i]) * decay;
    m[i] = mi;
    v[i] = vi;
    p[i] = static_cast<P>(pi + ns * mi / denom);
  }
}

template <typename P, typename G, typename O>
void fused_update(P* p, const G* g, O* m, O* v, int64_t n, const StepScalars& s) {
  at::parallel_for(0, n, kFusedGrain,
                   [&](int64_t begin, int64_t end) { fused_range<P, G, O>(p, g, m, v, begin, end, s); });
}

template <typename P, typename G, typename O>
void run_fused(torch::Tensor& p, const torch::Tensor& g, torch::Tensor& m, torch::Tensor& v, const StepScalars& s) {
  fused_update<P, G, O>(p.data_ptr<P>(), g.data_ptr<G>(), m.data_ptr<O>(), v.data_ptr<O>(), p.numel(), s);
}

// The fused pass where it applies (contiguous CPU tensors of a supported dtype pair); false
// leaves everything untouched for the foreach path.
bool try_fused(torch::Tensor& p, const torch::Tensor& g, torch::Tensor& m, torch::Tensor& v, const StepScalars& s) {
  if (!p.device().is_cpu() || !g.device().is_cpu() || !p.is_contiguous() || !g.is_contiguous()) return false;
  const auto pt = p.scalar_type(), gt = g.scalar_type();
  if (pt == torch::kFloat && gt == torch::kFloat) {
    run_fused<float, float, float>(p, g, m, v, s);
  } else if (pt == torch::kDouble && gt == torch::kDouble) {
    run_fused<double, double, double>(p, g, m, v, s);
  } else if (pt == torch::kBFloat16 && gt == torch::kBFloat16) {
    run_fused<c10::BFloat16, c10::BFloat16, float>(p, g, m, v, s);
  } else if (pt == torch::kBFloat16 && gt == torch::kFloat) {
    run_fused<c10::BFloat16, float, float>(p, g, m, v, s);
  } else if (pt == torch::kHalf && gt == torch::kHalf) {
    run_fused<c10::Half, c10::Half, float>(p, g, m, v, s);
  } else if (pt == torch::kHalf && gt == torch::kFloat) {
    run_fused<c10::Half, float, float>(p, g, m, v, s);
  } else {
    return false;
  }
  // The writes went through raw pointers: tell autograd the parameter changed, as an in-place
  // op would.
  torch::autograd::impl::bump_version(p);
  return true;
}

struct ForeachItem {
  torch::Tensor p, g, m, v;
  double neg_step, bc2_sqrt;
};

// One chunk of parameters sharing (param dtype, grad dtype): the same math as fused_update in
// batched ops. Same-dtype lists take the multi-tensor CUDA kernels; the rest falls back to
// per-tensor ops inside ATen with the same result. The clipping coefficient c folds into the
// moment updates' scalars ((1 - b1) c, (1 - b2) c^2), so the gradients are read, never written.
void foreach_chunk(const std::vector<ForeachItem>& items, const StepScalars& s) {
  std::vector<torch::Tensor> P, G, M, V;
  std::vector<c10::Scalar> neg_step, bc2_sqrt;
  for (const auto& it : items) {
    P.push_back(it.p);
    G.push_back(it.g);
    M.push_back(it.m);
    V.push_back(it.v);
    neg_step.emplace_back(it.neg_step);
    bc2_sqrt.emplace_back(it.bc2_sqrt);
  }
  at::_foreach_mul_(M, s.beta1);
  at::_foreach_add_(M, G, s.one_minus_beta1 * s.grad_scale);
  at::_foreach_mul_(V, s.beta2);
  at::_foreach_addcmul_(V, G, G, s.one_minus_beta2 * s.grad_scale * s.grad_scale);
  auto D = at::_foreach_sqrt(V);  // the chunk's one temporary per parameter, moment dtype
  at::_foreach_div_(D, bc2_sqrt);
  at::_foreach_add_(D, s.eps);
  if (P.front().scalar_type() == M.front().scalar_type()) {
    if (s.decay != 1.0) at::_foreach_mul_(P, s.decay);
    at::_foreach_addcdiv_(P, M, D, neg_step);
    return;
  }
  // A bfloat16 / float16 parameter: form the new value in float32 inside D, then round once.
  at::_foreach_reciprocal_(D);
  at::_foreach_mul_(D, M);           // m / denom
  at::_foreach_mul_(D, neg_step);    // -lr / bc1 * m / denom
  at::_foreach_add_(D, P, s.decay);  // + (1 - lr wd) p
  for (size_t i = 0; i < P.size(); ++i) P[i].copy_(D[i]);
}

void foreach_update(std::vector<ForeachItem>& items, const StepScalars& s) {
  // Group by dtype pair (keeping the parameters' order inside a group), then chunk.
  std::map<std::pair<int, int>, std::vector<ForeachItem>> groups;
  for (auto& it : items)
    groups[{static_cast<int>(it.p.scalar_type()), static_cast<int>(it.g.scalar_type())}].push_back(std::move(it));
  for (auto& [key, group] : groups) {
    std::vector<ForeachItem> chunk;
    int64_t elements = 0;
    for (auto& it : group) {
      if (!chunk.empty() && elements + it.p.numel() > kForeachChunkElements) {
        foreach_chunk(chunk, s);
        chunk.clear();
        elements = 0;
      }
      elements += it.p.numel();
      chunk.push_back(std::move(it));
    }
    if (!chunk.empty()) foreach_chunk(chunk, s);
  }
}

void check_option(bool ok, const char* key, double value, const char* expected) {
  check(ok, "AdamW: ", key, " must be ", expected, ", got ", value);
}

}  // namespace

AdamW::AdamW(std::vector<std::pair<std::string, torch::Tensor>> parameters, AdamWOptions options, AdamWKernel kernel)
    : parameters_(std::move(parameters)), options_(options), kernel_(kernel) {
  const auto& o = options_;
  check_option(std::isfinite(o.lr) && o.lr >= 0, "optim.lr", o.lr, "finite and >= 0");
  check_option(o.beta1 >= 0 && o.beta1 < 1, "optim.beta1", o.beta1, "in [0, 1)");
  check_option(o.beta2 >= 0 && o.beta2 < 1, "optim.beta2", o.beta2, "in [0, 1)");
  check_option(std::isfinite(o.eps) && o.eps >= 0, "optim.eps", o.eps, "finite and >= 0");
  check_option(std::isfinite(o.weight_decay) && o.weight_decay >= 0, "optim.weight_decay", o.weight_decay,
               "finite and >= 0");
  check_option(std::isfinite(o.grad_clip_norm) && o.grad_clip_norm >= 0, "optim.grad_clip_norm", o.grad_clip_norm,
               "finite and >= 0 (0 disables clipping)");
  check(!parameters_.empty(), "AdamW: no parameters to optimise");
  std::set<std::string> names;
  std::unordered_set<const void*> impls;
  const auto device = parameters_.front().second.defined() ? parameters_.front().second.device() : torch::kCPU;
  for (const auto& [name, p] : parameters_) {
    check(!name.empty(), "AdamW: a parameter has an empty name");
    check(names.insert(name).second, "AdamW: parameter name '", name, "' is listed twice");
    check(p.defined(), "AdamW: parameter '", name, "' is an undefined tensor");
    check(p.layout() == torch::kStrided, "AdamW: parameter '", name, "' is not a dense tensor");
    check(p.is_floating_point(), "AdamW: parameter '", name, "' is ", dtype_name(p.scalar_type()),
          ", expected a floating-point tensor");
    check(p.is_leaf(), "AdamW: parameter '", name, "' is not a leaf tensor (it was computed from other tensors)");
    check(p.requires_grad(), "AdamW: parameter '", name, "' does not require grad");
    check(p.device() == device, "AdamW: parameter '", name, "' is on ", p.device(), ", the first parameter on ",
          device);
    check(impls.insert(p.unsafeGetTensorImpl()).second, "AdamW: parameter '", name,
          "' is the same tensor as an earlier parameter");
  }
  slots_.resize(parameters_.size());
}

namespace {

// The gradient of parameter `name`, checked against it; undefined if it has none.
torch::Tensor checked_grad(const std::string& name, const torch::Tensor& p) {
  const auto& g = p.grad();
  if (!g.defined()) return g;
  check(g.layout() == torch::kStrided, "AdamW: the gradient of '", name, "' is not dense");
  check(g.sizes() == p.sizes(), "AdamW: the gradient of '", name, "' has shape ", g.sizes(), ", the parameter ",
        p.sizes());
  check(g.device() == p.device(), "AdamW: the gradient of '", name, "' is on ", g.device(), ", the parameter on ",
        p.device());
  check(g.is_floating_point(), "AdamW: the gradient of '", name, "' is ", dtype_name(g.scalar_type()));
  return g;
}

}  // namespace

torch::Tensor AdamW::clip_gradients() {
  torch::NoGradGuard no_grad;
  // Gradients grouped by dtype: float32 / float64 lists take one batched norm each; reduced
  // precision gradients are reduced in float32 (a bfloat16 norm would carry three digits).
  std::map<int, std::vector<torch::Tensor>> groups;
  bool any_double = false;
  for (const auto& [name, p] : parameters_) {
    auto g = checked_grad(name, p);
    if (!g.defined()) continue;
    any_double = any_double || g.scalar_type() == torch::kDouble;
    groups[static_cast<int>(g.scalar_type())].push_back(g);
  }
  grad_scale_ = 1.0;
  if (groups.empty()) return torch::zeros({}, torch::TensorOptions().dtype(torch::kDouble));
  const auto total_dtype = any_double ? torch::kDouble : torch::kFloat;
  std::vector<torch::Tensor> norms;
  for (const auto& [dtype, grads] : groups) {
    const auto t = static_cast<torch::ScalarType>(dtype);
    if (t == torch::kFloat || t == torch::kDouble) {
      for (auto& n : at::_foreach_norm(grads)) norms.push_back(n.to(total_dtype));
    } else {
      for (const auto& g : grads)
        norms.push_back(at::linalg_vector_norm(g, 2, c10::nullopt, false, torch::kFloat).to(total_dtype));
    }
  }
  // ref: torch/nn/utils/clip_grad.h: the norm of the per-tensor norms.
  const auto total = norms.size() == 1 ? norms.front() : at::stack(norms).norm();
  if (options_.grad_clip_norm > 0 && !total.is_cpu()) {
    // max_norm / (norm + 1e-6), clamped to 1, applied on the device (clip_grad_norm_'s form).
    const auto coef = (options_.grad_clip_norm / (total + 1e-6)).clamp_max(1.0);
    for (auto& [dtype, grads] : groups)
      for (auto& g : grads) g.mul_(coef.to(g.scalar_type()));
    return total;
  }
  // A CPU tensor is read where it lies: there is no device to wait for.
  const double norm = total_dtype == torch::kDouble ? *total.data_ptr<double>() : *total.data_ptr<float>();
  if (options_.grad_clip_norm > 0) {
    // max_norm / (norm + 1e-6) in the total's dtype, as clip_grad_norm_ forms it.
    const double coef = total_dtype == torch::kDouble
                            ? options_.grad_clip_norm / (norm + 1e-6)
                            : static_cast<double>(static_cast<float>(options_.grad_clip_norm) /
                                                  (static_cast<float>(norm) + static_cast<float>(1e-6)));
    if (coef < 1.0) grad_scale_ = coef;  // applied by step() as it reads the gradients
  }
  return total;
}

void AdamW::step(double lr) {
  check(std::isfinite(lr) && lr >= 0, "AdamW.step: the learning rate must be finite and >= 0, got ", lr);
  // Every gradient is checked before anything changes, so a bad one leaves the state intact.
  std::vector<torch::Tensor> grads(parameters_.size());
  for (size_t i = 0; i < parameters_.size(); ++i) grads[i] = checked_grad(parameters_[i].first, parameters_[i].second);
  torch::NoGradGuard no_grad;
  ++steps_;
  const auto& o = options_;
  StepScalars s{
      1.0 - lr * o.weight_decay, o.beta1, 1.0 - o.beta1, o.beta2, 1.0 - o.beta2, 0.0, o.eps, 0.0, grad_scale_};
  grad_scale_ = 1.0;
  std::vector<ForeachItem> foreach_items;
  for (size_t i = 0; i < parameters_.size(); ++i) {
    const auto& g = grads[i];
    if (!g.defined()) continue;
    auto& p = parameters_[i].second;
    auto& slot = slots_[i];
    if (!slot.exp_avg.defined()) {
      const auto opts = p.options().dtype(moment_dtype(p.scalar_type()));
      slot.exp_avg = torch::zeros(p.sizes(), opts);
      slot.exp_avg_sq = torch::zeros(p.sizes(), opts);
    }
    slot.step += 1;
    // Each parameter's own count, as torch keeps it per parameter state.
    const auto t = static_cast<double>(slot.step);
    const double bc1 = 1.0 - std::pow(o.beta1, t), bc2 = 1.0 - std::pow(o.beta2, t);
    s.neg_step = -(lr / bc1);
    s.bc2_sqrt = std::sqrt(bc2);
    if (kernel_ != AdamWKernel::kForeach && try_fused(p, g, slot.exp_avg, slot.exp_avg_sq, s)) continue;
    foreach_items.push_back({p, g, slot.exp_avg, slot.exp_avg_sq, s.neg_step, s.bc2_sqrt});
  }
  // Per-item constants travel in the items; the common ones in s.
  if (!foreach_items.empty()) foreach_update(foreach_items, s);
}

void AdamW::zero_grad() {
  for (auto& [name, p] : parameters_) p.mutable_grad().reset();
  grad_scale_ = 1.0;
}

std::map<std::string, torch::Tensor> AdamW::state() const {
  std::map<std::string, torch::Tensor> out;
  out["step"] = torch::tensor(steps_, torch::kLong);
  for (size_t i = 0; i < parameters_.size(); ++i) {
    const auto& name = parameters_[i].first;
    const auto& p = parameters_[i].second;
    const auto& slot = slots_[i];
    const auto cpu = torch::TensorOptions().dtype(moment_dtype(p.scalar_type()));
    const auto copy = [&](const torch::Tensor& m) {
      // copy = true: on the CPU .to() would otherwise return the live moment itself.
      return m.defined() ? m.to(torch::kCPU, /*non_blocking=*/false, /*copy=*/true) : torch::zeros(p.sizes(), cpu);
    };
    out["exp_avg." + name] = copy(slot.exp_avg);
    out["exp_avg_sq." + name] = copy(slot.exp_avg_sq);
    out["param_step." + name] = torch::tensor(slot.step, torch::kLong);
  }
  return out;
}

namespace {

// The value of an integer scalar entry, or a problem appended to `problems`.
std::optional<int64_t> int_scalar(const std::string& key, const torch::Tensor& t, std::vector<std::string>& problems) {
  if (!t.defined() || t.numel() != 1 || t.is_floating_point() || t.is_complex() || t.scalar_type() == torch::kBool) {
    problems.push_back(
        detail::concat(key, " is ", t.defined() ? describe(t) : "undefined", ", expected an int64 scalar"));
    return std::nullopt;
  }
  return t.to(torch::kCPU).reshape({}).item<int64_t>();
}

std::string join(const std::vector<std::string>& parts, const char* sep) {
  std::string out;
  for (const auto& p : parts) out += (out.empty() ? "" : sep) + p;
  return out;
}

}  // namespace

void AdamW::load_state(const std::map<std::string, torch::Tensor>& state) {
  std::vector<std::string> missing, unexpected, problems;
  std::set<std::string> expected{"step"};
  const auto find = [&](const std::string& key) -> const torch::Tensor* {
    const auto it = state.find(key);
    if (it == state.end()) {
      missing.push_back(key);
      return nullptr;
    }
    return &it->second;
  };
  std::optional<int64_t> step;
  if (const auto* t = find("step")) {
    step = int_scalar("step", *t, problems);
    if (step && *step < 0) problems.push_back(detail::concat("step is ", *step, ", expected >= 0"));
  }
  std::vector<int64_t> param_steps(parameters_.size(), 0);
  for (size_t i = 0; i < parameters_.size(); ++i) {
    const auto& [name, p] = parameters_[i];
    for (const char* prefix : {"exp_avg.", "exp_avg_sq."}) {
      const auto key = prefix + name;
      expected.insert(key);
      const auto* t = find(key);
      if (t == nullptr) continue;
      if (!t->defined() || !t->is_floating_point() || t->sizes() != p.sizes())
        problems.push_back(detail::concat(key, " is ", t->defined() ? describe(*t) : "undefined",
                                          ", expected a floating-point tensor of shape ", p.sizes()));
    }
    const auto key = "param_step." + name;
    expected.insert(key);
    if (const auto* t = find(key)) {
      const auto v = int_scalar(key, *t, problems);
      if (v && (*v < 0 || (step && *v > *step)))
        problems.push_back(detail::concat(key, " is ", *v, ", expected in [0, step = ", step.value_or(0), "]"));
      if (v) param_steps[i] = *v;
    }
  }
  for (const auto& [key, t] : state)
    if (!expected.count(key)) unexpected.push_back(key);
  std::vector<std::string> parts;
  if (!missing.empty()) parts.push_back("missing " + join(missing, ", "));
  if (!unexpected.empty()) parts.push_back("unexpected " + join(unexpected, ", "));
  for (const auto& p : problems) parts.push_back(p);
  check(parts.empty(), "AdamW optimizer state does not match the parameters: ", join(parts, "; "));

  torch::NoGradGuard no_grad;
  for (size_t i = 0; i < parameters_.size(); ++i) {
    const auto& name = parameters_[i].first;
    const auto& p = parameters_[i].second;
    auto& slot = slots_[i];
    const auto opts = p.options().dtype(moment_dtype(p.scalar_type()));
    const auto load = [&](const std::string& key) {
      return state.at(key).to(opts, /*non_blocking=*/false, /*copy=*/true).contiguous();
    };
    slot.exp_avg = load("exp_avg." + name);
    slot.exp_avg_sq = load("exp_avg_sq." + name);
    slot.step = param_steps[i];
  }
  steps_ = *step;
  grad_scale_ = 1.0;
}

}  // namespace fibertune
