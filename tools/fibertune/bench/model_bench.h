// `fibertune model bench`: pi0.5 training-step and sampling latency on this machine, side by
// side in one run with the same threads, device and random weights (latency does not depend on
// their values). Rows:
//   train            forward_train + backward + AdamW step: the Baseline (task loss, hook off)
//   train+recompute  the same with per-layer activation recompute (the ratio is its cost)
//   fibertune        the hook on and the FiberTune objective (probe update, ridge filter,
//                    alignment through the fixed adapter to a fixed random teacher target of
//                    C-RADIOv3-L's width, rank prior) added to the loss: the ratio is
//                    FiberTune's training overhead without the teacher's forward pass
//   fibertune+recompute  the same with recompute
//   sample           sample_actions: one prefix pass, then num_inference_steps expert-only
//                    passes over the cached prefix keys / values
//   sample-uncached  the same Euler steps with a full prefix + suffix pass each step (what the
//                    cache saves); the table reports the largest difference of the two results
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

namespace fibertune {

struct ModelBenchOptions {
  std::string config = "pi05-tiny";  // a named config or a config JSON (models/configs.h)
  bool train_only = false;           // only the `train` row (what bench/pi05_eager.py compares against)
  int batch = 8;
  int cameras = 2;
  int repeat = 5;
  std::string device = "cpu";     // cpu, cuda, cuda:N (timings synchronise the device)
  std::string dtype = "float32";  // the policy's precision: float32 or bfloat16 (set_precision)
  std::string json_path;          // optional JSON copy of the table
};

struct ModelBenchRow {
  std::string name;
  double median_s, min_s, ratio;       // ratio: to the row's reference (train, or sample)
  double samples_per_s;                // batch / median_s
  std::optional<uint64_t> peak_bytes;  // peak memory over the row's calls (nn/device.h)
};

// Runs the measurements, prints the table and returns its rows. Throws fibertune::Error on an
// unknown config or non-positive sizes.
std::vector<ModelBenchRow> run_model_bench(const ModelBenchOptions& options);

}  // namespace fibertune
