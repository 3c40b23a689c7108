#include "bench/objective_bench.h"

#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <functional>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "bench/timing.h"
#include "core/atomic_file.h"
#include "core/error.h"
#include "nn/device.h"
#include "nn/linalg.h"
#include "nn/runtime.h"
#include "objective/alignment.h"
#include "objective/literal.h"
#include "objective/objective.h"

namespace fibertune {
namespace {

struct Shape {
  const char* name;
  int64_t b, t, d, dt, h, k;
};

// ref: paper Appendix B.4 (pi0.5 prefix layer 8, width 2048; OpenVLA-OFT layer 16, width 4096;
// RADIO-L teacher width 1024; adapter width 2048; 7-D action probe; batch 8 x 256 tokens).
const Shape& find_shape(const std::string& name) {
  static const Shape kShapes[] = {{"pi05", 8, 256, 2048, 1024, 2048, 7}, {"openvla-oft", 8, 256, 4096, 1024, 2048, 7}};
  for (const auto& s : kShapes)
    if (name == s.name) return s;
  fail("unknown bench shape '", name, "' (expected pi05 or openvla-oft)");
}

using bench::median;
using bench::seconds;

double max_rel_diff(const torch::Tensor& a, const torch::Tensor& b) {
  const double scale = std::max(b.abs().max().item<double>(), 1e-30);
  return (a - b).abs().max().item<double>() / scale;
}

// Matrix-multiply FLOPs of the production path, forward + backward (2 per multiply-add),
// outside the Gram eigen-decomposition, which the floor adds as a measured time (forming the
// Gram matrix by syrk included). Element-wise work is not counted: the floor is the GEMM work.
double production_flops(const Shape& s) {
  const double n = static_cast<double>(s.b * s.t), d = s.d, dt = s.dt, h = s.h, k = s.k;
  const double filter = 2 * (4 * n * d * k + 2 * n * k * k);      // (R W^T) M W, fwd + bwd
  const double adapter = 2 * (2 * n * (d * h + h * h + h * dt));  // fwd + input grads only
  const double m = std::min(n, d);                                // Gram or covariance side
  const double rank = 2 * m * m * m                               // V diag(g) V^T
                      + 2 * n * d * m;                            // X G or G X
  return filter + adapter + rank;
}

ObjectiveBenchRow measure_shape(const Shape& s, int repeat, const torch::Device& device) {
  torch::manual_seed(0);
  const auto opts = torch::TensorOptions().dtype(torch::kFloat).device(device);
  const int64_t n = s.b * s.t;
  // Tokens with a decaying spectrum (a non-isotropic residual: covariance eigenvalues spread
  // over e^8 ~ 3e3) and a probe whose rows carry real energy, so the filter removes something.
  // A spread near float32's resolution (1e7) would measure round-off, not the path: there both
  // paths' rank-prior gradients sit ~2e-4 from a float64 evaluation, and from each other.
  const auto basis = std::get<0>(torch::linalg_qr(torch::randn({s.d, s.d}, opts)));
  const auto scales = torch::exp(-torch::arange(s.d, opts) / (s.d / 4.0));
  const auto tokens_data = torch::matmul(torch::randn({s.b, s.t, s.d}, opts) * scales, basis.t());
  const auto teacher = torch::randn({s.b, s.t, s.dt}, opts);
  const auto w = torch::randn({s.k, s.d}, opts) * 0.05;
  FixedAdapter adapter(FixedAdapterOptions(s.d, s.dt).hidden(s.h).seed(0));
  adapter->to(device);
  const auto spec = variant_spec(Variant::kFiberTune);
  const AuxSchedule lambdas;

  torch::Tensor prod_value, prod_grad, lit_value, lit_grad;
  auto production = [&] {
    const auto x = tokens_data.clone().requires_grad_(true);
    const RidgeFilter filter(w, kDefaultRidgeEta);
    const auto l = aux_losses(x, prepare_teacher(teacher), &filter, adapter.get(), spec);
    const auto total = lambdas.lambda_align * l.align + lambdas.lambda_rank * l.rank;
    total.backward();
    prod_value = total.detach();
    prod_grad = x.grad();
  };
  auto literal = [&] {
    const auto x = tokens_data.clone().requires_grad_(true);
    const auto l = literal_aux_terms(x, teacher, w, kDefaultRidgeEta, *adapter, spec);
    const auto total = lambdas.lambda_align * l.align + lambdas.lambda_rank * l.rank;
    total.backward();
    lit_value = total.detach();
    lit_grad = x.grad();
  };
  // Device work is timed to its end.
  const auto timed = [&](const std::function<void()>& f) {
    return seconds([&] {
      f();
      synchronize(device);
    });
  };
  reset_peak_memory(device);
  production();  // warm-up (allocator, BLAS buffers)
  synchronize(device);
  const auto production_peak = peak_memory_bytes(device);
  literal();
  std::vector<double> tp, tl;
  for (int i = 0; i < repeat; ++i) {  // interleaved, so drift affects both paths alike
    tp.push_back(timed(production));
    tl.push_back(timed(literal));
  }

  // The GEMM rate at the adapter's dominant shape, and the production Gram eigen-decomposition.
  const auto a = torch::randn({n, s.d}, opts), bmat = torch::randn({s.d, s.h}, opts);
  std::vector<double> tg, te;
  const auto x = tokens_data.reshape({n, s.d});
  const bool gram = n <= s.d;
  for (int i = 0; i < std::max(repeat, 3); ++i) {
    tg.push_back(timed([&] { (void)torch::mm(a, bmat); }));
    te.push_back(timed([&] { (void)gram_eigh(x, gram, 1.0 / (n - 1)); }));
  }

  ObjectiveBenchRow row{};
  row.shape = s.name;
  row.b = s.b, row.t = s.t, row.d = s.d, row.dt = s.dt, row.h = s.h, row.k = s.k;
  row.production_s = median(tp);
  row.literal_s = median(tl);
  row.ratio = row.literal_s / row.production_s;
  row.max_rel_diff = std::max(max_rel_diff(prod_value, lit_value), max_rel_diff(prod_grad, lit_grad));
  row.gemm_gflops = 2.0 * n * s.d * s.h / median(tg) / 1e9;
  row.production_gflop = production_flops(s) / 1e9;
  row.eig_s = median(te);
  row.floor_s = row.production_gflop / row.gemm_gflops + row.eig_s;
  row.over_floor = row.production_s / row.floor_s;
  row.production_peak_bytes = production_peak;
  return row;
}

}  // namespace

void run_objective_bench(const ObjectiveBenchOptions& options) {
  const torch::Device device = parse_device(options.device, "objective bench --device");
  fmt::print("{}\n", runtime_summary());
  fmt::print(
      "forward + backward of lambda_align L_align + lambda_rank L_rank (fibertune variant), "
      "float32 on {}, median of {}; peak memory: {}\n\n",
      device.str(), options.repeat, memory_source(device));
  fmt::print("{:<12} {:>6} {:>5} {:>5} {:>5} {:>5} | {:>12} {:>10} {:>7} {:>12} | {:>8} {:>7} {:>10} {:>8} {:>10}\n",
             "shape", "N", "d", "d_t", "h", "k", "production_s", "literal_s", "ratio", "max_rel_diff", "GEMM_GF/s",
             "GFLOP", "gram_eig_s", "floor_s", "prod/floor");
  nlohmann::json json = nlohmann::json::array();
  for (const auto& name : options.shapes) {
    const auto r = measure_shape(find_shape(name), options.repeat, device);
    fmt::print(
        "{:<12} {:6} {:5} {:5} {:5} {:5} | {:12.3f} {:10.3f} {:6.2f}x {:12.2e} | {:8.1f} {:7.1f} {:10.3f} {:8.3f} {:9.2f}x\n",
        r.shape, r.b * r.t, r.d, r.dt, r.h, r.k, r.production_s, r.literal_s, r.ratio, r.max_rel_diff, r.gemm_gflops,
        r.production_gflop, r.eig_s, r.floor_s, r.over_floor);
    std::fflush(stdout);
    json.push_back({{"shape", r.shape},
                    {"B", r.b},
                    {"T", r.t},
                    {"d", r.d},
                    {"d_t", r.dt},
                    {"h", r.h},
                    {"k", r.k},
                    {"production_s", r.production_s},
                    {"literal_s", r.literal_s},
                    {"ratio", r.ratio},
                    {"max_rel_diff", r.max_rel_diff},
                    {"gemm_gflops", r.gemm_gflops},
                    {"production_gflop", r.production_gflop},
                    {"eig_s", r.eig_s},
                    {"floor_s", r.floor_s},
                    {"over_floor", r.over_floor},
                    {"device", device.str()},
                    {"production_peak_bytes",
                     r.production_peak_bytes ? nlohmann::json(*r.production_peak_bytes) : nlohmann::json(nullptr)}});
  }
  if (!options.json_path.empty()) write_file_atomically(options.json_path, json.dump(2) + "\n");
}

}  // namespace fibertune
