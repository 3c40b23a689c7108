// Gradient all-reduce benchmark: ProcessGroup::average_gradients on local Gloo ranks, bucketed
// (the default 25 MiB buckets) against one all-reduce per tensor (bucket_bytes = 1, so every
// tensor is its own bucket and is reduced in place without a copy), measured alternately in one
// run. Gradient sets: pi05-tiny's real parameters (0.25M in 111 tensors), and transformer-shaped
// sets of 1M and 50M parameters. Time per call is the median of the rank-averaged times; effective bandwidth
// is gradient bytes / time (the "algorithm bandwidth" of NCCL's tests).
//
//   distributed_bench [--nproc N] [--iters N]
//
// Started by hand it launches itself N times (train/launch.h); each worker joins the group.
#include "bench/timing.h"
#include "core/error.h"
#include "models/configs.h"
#include "models/pi05.h"
#include "train/distributed.h"
#include "train/launch.h"

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <string>
#include <vector>

#include <fmt/format.h>

namespace fibertune {
namespace {

struct GradientSet {
  std::string name;
  std::vector<torch::Tensor> parameters;  // each with a defined float32 gradient
};

void fill_gradients(std::vector<torch::Tensor>& parameters) {
  for (auto& p : parameters) p.mutable_grad() = torch::randn_like(p);
}

GradientSet pi05_tiny_set() {
  Pi05 model(pi05_config("pi05-tiny"));
  GradientSet set{"pi05-tiny", {}};
  for (auto& p : model->parameters()) set.parameters.push_back(p.detach().clone().requires_grad_());
  fill_gradients(set.parameters);
  return set;
}

// Transformer-shaped gradients: `layers` layers of width d (q, k, v, o [d, d]; up, gate [4d, d];
// down [d, 4d]; two norm weights and four biases [d]).
GradientSet transformer_set(const std::string& name, int layers, int64_t d) {
  GradientSet set{name, {}};
  for (int layer = 0; layer < layers; ++layer) {
    for (int i = 0; i < 4; ++i) set.parameters.push_back(torch::zeros({d, d}).requires_grad_());
    set.parameters.push_back(torch::zeros({4 * d, d}).requires_grad_());
    set.parameters.push_back(torch::zeros({4 * d, d}).requires_grad_());
    set.parameters.push_back(torch::zeros({d, 4 * d}).requires_grad_());
    for (int i = 0; i < 6; ++i) set.parameters.push_back(torch::zeros({d}).requires_grad_());
  }
  fill_gradients(set.parameters);
  return set;
}

int64_t count(const GradientSet& set) {
  int64_t n = 0;
  for (const auto& p : set.parameters) n += p.numel();
  return n;
}

// One call's time, averaged over the ranks (they start together after a barrier and finish
// within one all-reduce of each other).
double time_call(ProcessGroup& group, GradientSet& set, int64_t bucket_bytes) {
  group.barrier();
  const double local = bench::seconds([&] { group.average_gradients(set.parameters, bucket_bytes); });
  return group.mean({local})[0];
}

int run_worker(int iters) {
  const auto placement = placement_from_environment();
  DistributedOptions options;
  options.backend = "gloo";
  ProcessGroup group(placement, options, torch::kCPU);
  torch::manual_seed(0);
  std::vector<GradientSet> sets;
  sets.push_back(pi05_tiny_set());
  sets.push_back(transformer_set("1M (4 x d128)", 4, 128));     // 1.05M in 52 tensors
  sets.push_back(transformer_set("50M (12 x d512)", 12, 512));  // 50.4M in 156 tensors
  if (group.is_main()) {
    fmt::print("average_gradients on {} local Gloo ranks, {} timed calls each, float32 gradients\n",
               static_cast<long long>(group.world_size()), iters);
    fmt::print("{:<18} {:>10} {:>8} | {:>12} {:>10} | {:>12} {:>10} | {:>7}\n", "set", "params", "tensors",
               "bucketed ms", "GB/s", "per-tensor ms", "GB/s", "ratio");
  }
  // The fixed cost of one call: the layout check alone (no gradients defined).
  std::vector<torch::Tensor> no_grads{torch::zeros({1}).requires_grad_()};
  std::vector<double> check_times;
  for (int i = 0; i < iters; ++i) {
    group.barrier();
    check_times.push_back(group.mean({bench::seconds([&] { group.average_gradients(no_grads); })})[0]);
  }
  for (auto& set : sets) {
    std::vector<double> bucketed, per_tensor;
    for (int i = 0; i < 2; ++i) {  // warm-up: buffers allocated, Gloo pairs connected
      time_call(group, set, 25 << 20);
      time_call(group, set, 1);
    }
    for (int i = 0; i < iters; ++i) {  // alternated, so drifts hit both alike
      bucketed.push_back(time_call(group, set, 25 << 20));
      per_tensor.push_back(time_call(group, set, 1));
    }
    if (group.is_main()) {
      const double bytes = static_cast<double>(count(set)) * 4.0;
      const double b = bench::median(bucketed), t = bench::median(per_tensor);
      fmt::print("{:<18} {:10} {:8} | {:12.3f} {:10.3f} | {:12.3f} {:10.3f} | {:6.2f}x\n", set.name,
                 static_cast<long long>(count(set)), set.parameters.size(), b * 1e3, bytes / b / 1e9, t * 1e3,
                 bytes / t / 1e9, t / b);
    }
  }
  if (group.is_main()) {
    fmt::print("layout check alone (one 2-element all-reduce per call): {:.3f} ms\n", bench::median(check_times) * 1e3);
  }
  return 0;
}

}  // namespace
}  // namespace fibertune

int main(int argc, char** argv) {
  int nproc = 2;
  int iters = 20;
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string flag = argv[i];
    if (flag == "--nproc")
      nproc = std::atoi(argv[i + 1]);
    else if (flag == "--iters")
      iters = std::atoi(argv[i + 1]);
    else {
      fmt::print(stderr, "usage: distributed_bench [--nproc N] [--iters N]\n");
      return 2;
    }
  }
  try {
    if (!fibertune::distributed_backend_available("gloo")) {
      fmt::print(stderr, "distributed_bench: this build has no c10d Gloo backend (Debian: libgloo-dev)\n");
      return 1;
    }
    if (!fibertune::is_launched_worker()) {
      fibertune::LaunchOptions options;
      options.nproc_per_node = nproc;
      return fibertune::launch_workers(options, std::vector<std::string>(argv, argv + argc));
    }
    return fibertune::run_worker(std::max(1, iters));
  } catch (const std::exception& e) {
    fmt::print(stderr, "error: {}\n", e.what());
    return 1;
  }
}
