#include "bench/optim_bench.h"

#include <torch/torch.h>

#include <fmt/format.h>
#include <cmath>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <utility>

#include "bench/timing.h"
#include "core/atomic_file.h"
#include "core/error.h"
#include "models/configs.h"
#include "models/pi05.h"
#include "train/adamw.h"

namespace fibertune {
namespace {

using Named = std::vector<std::pair<std::string, torch::Tensor>>;

// One transformer block of width 1024 (fused QKV, output projection, a 4x MLP, two norms):
// 12.58M parameters.
Named synthetic_set(double millions, torch::ScalarType dtype) {
  const std::vector<std::pair<std::string, std::vector<int64_t>>> block = {
      {"qkv", {3072, 1024}},  {"out", {1024, 1024}}, {"up", {4096, 1024}},
      {"down", {1024, 4096}}, {"norm1", {1024}},     {"norm2", {1024}}};
  int64_t per_block = 0;
  for (const auto& [name, shape] : block) per_block += shape[0] * (shape.size() > 1 ? shape[1] : 1);
  const auto blocks = std::max<int64_t>(1, std::llround(millions * 1e6 / static_cast<double>(per_block)));
  Named out;
  for (int64_t b = 0; b < blocks; ++b)
    for (const auto& [name, shape] : block)
      out.emplace_back("blocks." + std::to_string(b) + "." + name, (torch::randn(shape) * 0.02).to(dtype));
  return out;
}

Named model_set(const std::string& config, torch::ScalarType dtype) {
  Pi05 model(pi05_config(config));
  Named out;
  for (const auto& item : model->named_parameters())
    out.emplace_back(item.key(), item.value().detach().to(dtype).clone());
  return out;
}

// Fresh leaf copies of `values` with requires_grad and the given gradients (copied).
Named leaves(const Named& values, const std::vector<torch::Tensor>& grads) {
  Named out;
  for (size_t i = 0; i < values.size(); ++i) {
    auto p = values[i].second.clone().requires_grad_(true);
    p.mutable_grad() = grads[i].clone();
    out.emplace_back(values[i].first, p);
  }
  return out;
}

void restore_grads(const Named& params, const std::vector<torch::Tensor>& grads) {
  for (size_t i = 0; i < params.size(); ++i) params[i].second.mutable_grad().copy_(grads[i]);
}

double max_rel_diff(const Named& a, const Named& b) {
  double diff = 0, scale = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    const auto x = a[i].second.detach().to(torch::kFloat64), y = b[i].second.detach().to(torch::kFloat64);
    diff = std::max(diff, (x - y).abs().max().item<double>());
    scale = std::max(scale, y.abs().max().item<double>());
  }
  return scale > 0 ? diff / scale : diff;
}

// A steppable implementation: its parameters and one timed step.
struct Impl {
  std::string name;
  Named params;
  std::function<void()> step;
  std::vector<double> times;
};

}  // namespace

std::vector<OptimBenchRow> run_optim_bench(const OptimBenchOptions& o) {
  check(o.repeat > 0, "model bench-optim: --repeat must be positive, got ", o.repeat);
  check(o.synthetic_millions >= 0, "model bench-optim: --synthetic-millions must be >= 0, got ", o.synthetic_millions);
  check(o.dtype == "float32" || o.dtype == "bfloat16", "model bench-optim: --dtype must be float32 or bfloat16, got '",
        o.dtype, "'");
  const auto dtype = o.dtype == "float32" ? torch::kFloat32 : torch::kBFloat16;
  // LeRobot's pi0.5 defaults; a gradient scale that makes clipping act (norm > 1).
  AdamWOptions options;
  options.grad_clip_norm = o.clip ? 1.0 : 0.0;
  const double lr = 1e-4;

  std::vector<std::pair<std::string, Named>> sets;
  torch::manual_seed(0);
  if (!o.config.empty()) sets.emplace_back(o.config, model_set(o.config, dtype));
  if (o.synthetic_millions > 0) {
    auto set = synthetic_set(o.synthetic_millions, dtype);
    int64_t count = 0;
    for (const auto& [name, p] : set) count += p.numel();
    // Named by its actual size: whole blocks of 12.58M.
    sets.emplace_back(fmt::format("synthetic-{:.0f}M", static_cast<double>(count) / 1e6), std::move(set));
  }
  check(!sets.empty(), "model bench-optim: nothing to measure (no --config and --synthetic-millions 0)");

  std::vector<OptimBenchRow> rows;
  for (auto& [set_name, values] : sets) {
    int64_t count = 0;
    std::vector<torch::Tensor> grads;
    for (const auto& [name, p] : values) {
      count += p.numel();
      grads.push_back((torch::randn(p.sizes()) * 1e-3).to(dtype));  // total norm ~1e-3 sqrt(N) > 1
    }
    std::vector<std::unique_ptr<Impl>> impls;
    {
      auto t = std::make_unique<Impl>();
      t->name = "torch";
      t->params = leaves(values, grads);
      std::vector<torch::Tensor> ps;
      for (const auto& [name, p] : t->params) ps.push_back(p);
      auto opt = std::make_shared<torch::optim::AdamW>(ps, torch::optim::AdamWOptions(lr)
                                                               .betas({options.beta1, options.beta2})
                                                               .eps(options.eps)
                                                               .weight_decay(options.weight_decay));
      const bool clip = o.clip;
      t->step = [opt, ps, clip] {
        if (clip) torch::nn::utils::clip_grad_norm_(ps, 1.0);
        opt->step();
      };
      impls.push_back(std::move(t));
    }
    for (auto [impl_name, kernel] :
         {std::pair{"fibertune", AdamWKernel::kAuto}, std::pair{"fibertune-foreach", AdamWKernel::kForeach}}) {
      auto t = std::make_unique<Impl>();
      t->name = impl_name;
      t->params = leaves(values, grads);
      auto opt = std::make_shared<AdamW>(t->params, options, kernel);
      const bool clip = o.clip;
      t->step = [opt, clip, lr] {
        if (clip) opt->clip_gradients();
        opt->step(lr);
      };
      impls.push_back(std::move(t));
    }
    // Interleaved so that drift in the machine's state hits every row alike; the first round
    // is the warm-up (moment allocation, page faults).
    for (int r = 0; r <= o.repeat; ++r) {
      for (auto& impl : impls) {
        restore_grads(impl->params, grads);
        const double s = bench::seconds(impl->step);
        if (r > 0) impl->times.push_back(s);
      }
    }
    const double base = bench::median(impls.front()->times);
    for (const auto& impl : impls) {
      const double med = bench::median(impl->times);
      rows.push_back({set_name, impl->name, count, med, *std::min_element(impl->times.begin(), impl->times.end()),
                      med / base, max_rel_diff(impl->params, impls.front()->params)});
    }
  }

  fmt::print("AdamW step{}, {} parameters, {} threads, median of {}\n", o.clip ? " + clip_grad_norm" : "", o.dtype,
             torch::get_num_threads(), o.repeat);
  fmt::print("{:<18} {:<18} {:>12} {:>11} {:>11} {:>7} {:>13}\n", "set", "impl", "params", "median ms", "min ms",
             "ratio", "max rel diff");
  for (const auto& r : rows)
    fmt::print("{:<18} {:<18} {:12} {:11.3f} {:11.3f} {:7.3f} {:13.3g}\n", r.set, r.impl,
               static_cast<long long>(r.params), r.median_s * 1e3, r.min_s * 1e3, r.ratio, r.max_rel_diff);
  if (!o.json_path.empty()) {
    nlohmann::json j = {
        {"dtype", o.dtype}, {"clip", o.clip}, {"threads", torch::get_num_threads()}, {"repeat", o.repeat}};
    j["rows"] = nlohmann::json::array();
    for (const auto& r : rows)
      j["rows"].push_back({{"set", r.set},
                           {"impl", r.impl},
                           {"params", r.params},
                           {"median_s", r.median_s},
                           {"min_s", r.min_s},
                           {"ratio", r.ratio},
                           {"max_rel_diff", r.max_rel_diff}});
    write_file_atomically(o.json_path, j.dump(2) + "\n");
  }
  return rows;
}

}  // namespace fibertune
