// `fibertune model bench-optim`: one optimiser step, global-norm gradient clipping included,
// over two parameter sets (the parameters of a named pi0.5 config and a synthetic set of
// transformer-block shapes), side by side in one run with the same threads and the same
// gradients. Rows per set:
//   torch              torch::nn::utils::clip_grad_norm_ + torch::optim::AdamW::step
//   fibertune          AdamW::clip_gradients + AdamW::step (kAuto: the fused CPU pass)
//   fibertune-foreach  the same with AdamWKernel::kForeach (the batched ops CUDA takes)
// Each timed step starts from the same gradients (restored untimed); the ratio is the row's
// median over torch's, and max_rel_diff the largest relative difference of the parameters
// from torch's after all steps (rounding only, for float32).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace fibertune {

struct OptimBenchOptions {
  std::string config = "pi05-tiny";  // pi0.5 config whose parameters form one set ("" skips it)
  double synthetic_millions = 50;    // size of the synthetic set in millions (0 skips it)
  std::string dtype = "float32";     // parameter and gradient dtype: float32 or bfloat16
  bool clip = true;                  // clip to norm 1 before each step (the gradients exceed it)
  int repeat = 10;                   // timed steps per row (median reported), after one warm-up
  std::string json_path;             // optional JSON copy of the table
};

struct OptimBenchRow {
  std::string set, impl;
  int64_t params;
  double median_s, min_s, ratio, max_rel_diff;
};

// Runs the measurements, prints the table and returns its rows. Throws fibertune::Error on an
// unknown config or dtype, or a non-positive repeat.
std::vector<OptimBenchRow> run_optim_bench(const OptimBenchOptions& options);

}  // namespace fibertune
