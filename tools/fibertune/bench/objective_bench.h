// `fibertune objective bench`: the production objective path against the literal
// transcription of the paper's formulas, side by side in one run with the same threads, at the
// paper's shapes. Reports each path's median time, their ratio, the largest relative
// difference of values and gradients, and the floor of the production path: its
// matrix-multiply FLOPs at the GEMM rate measured in the same run, plus its measured
// eigen-decomposition time.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace fibertune {

struct ObjectiveBenchOptions {
  std::vector<std::string> shapes = {"pi05", "openvla-oft"};
  int repeat = 3;
  std::string device = "cpu";  // cpu, cuda, cuda:N (timings synchronise the device)
  std::string json_path;       // optional JSON copy of the table
};

struct ObjectiveBenchRow {
  std::string shape;
  long long b, t, d, dt, h, k;
  double production_s, literal_s, ratio, max_rel_diff;
  double gemm_gflops, production_gflop, eig_s, floor_s, over_floor;
  std::optional<uint64_t> production_peak_bytes;  // over the production path's warm-up call
};

void run_objective_bench(const ObjectiveBenchOptions& options);

}  // namespace fibertune
