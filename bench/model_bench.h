// `fibertune model bench`: pi0.5 training-step and sampling latency on this machine, side by
// side in one run with the same threads and random weights (latency does not depend on their
// values). Rows:
//   train            forward_train + backward + AdamW step (the hook on)
//   train+recompute  the same with per-layer activation recompute (the ratio is its cost)
//   sample           sample_actions: one prefix pass, then num_inference_steps expert-only
//                    passes over the cached prefix keys / values
//   sample-uncached  the same Euler steps with a full prefix + suffix pass each step (what the
//                    cache saves); the table reports the largest difference of the two results
#pragma once

#include <string>
#include <vector>

namespace fibertune {

struct ModelBenchOptions {
  std::string config = "pi05-tiny";
  int batch = 8;
  int cameras = 2;
  int repeat = 5;
  std::string json_path;  // optional JSON copy of the table
};

struct ModelBenchRow {
  std::string name;
  double median_s, min_s, ratio;  // ratio: to the first row of its pair (train, sample)
};

// Runs the measurements, prints the table and returns its rows. Throws fibertune::Error on an
// unknown config or non-positive sizes.
std::vector<ModelBenchRow> run_model_bench(const ModelBenchOptions& options);

}  // namespace fibertune
