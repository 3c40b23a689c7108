// `fibertune model bench-teacher`: RADIO teacher encode latency on this machine, per variant,
// side by side in one run with the same threads. Weights are random (latency does not depend
// on their values). Each row reports the median encode time, the forward's matrix-multiply
// FLOPs, and its floor: those FLOPs at the GEMM rate measured in the same run at the model's
// own MLP shape ([T, D] x [D, 4D]), so `over_floor` says how far encode is from that GEMM.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace fibertune {

struct RadioBenchOptions {
  std::vector<std::string> variants = {"radio-tiny", "radio-l"};
  int size = 224;  // square input side in pixels (a multiple of each variant's patch size)
  int batch = 1;
  int repeat = 5;
  std::string device = "cpu";  // cpu, cuda, cuda:N (timings synchronise the device)
  std::string json_path;       // optional JSON copy of the table
};

struct RadioBenchRow {
  std::string variant;
  long long batch, size, tokens;
  double encode_s, gflop, gflops, gemm_gflops, floor_s, over_floor;
  std::optional<uint64_t> peak_bytes;  // over the warm-up and timed encodes
};

// Runs the measurements, prints the table and returns its rows. Throws on an unknown variant
// or a size that is not a multiple of a variant's patch size.
std::vector<RadioBenchRow> run_radio_bench(const RadioBenchOptions& options);

}  // namespace fibertune
