// `fibertune sim bench`: control steps per second of the pick-place benchmark on one core,
// measured side by side in one run: physics alone, and physics plus both cameras rendered
// (the configuration a vision policy is evaluated in), plus the render cost per frame. The
// target is >= 60 steps/s with both 128x128 cameras (2x real time at 30 Hz). Optionally
// follows with the scripted expert's success table (the benchmark's ceiling).
#pragma once

#include <filesystem>
#include <string>

namespace fibertune {

struct SimBenchOptions {
  int episodes = 4;      // expert episodes timed per configuration
  int image_size = 128;  // both cameras, square
  std::string renderer = "osmesa";
  int trials_per_color = 0;  // > 0: also evaluate the expert, this many trials per colour
  std::filesystem::path json_path;
};

// Prints the measurements (and the table) to stdout; writes JSON when json_path is set.
// Throws fibertune::Error if the benchmark was not built or the renderer cannot start.
void run_sim_bench(const SimBenchOptions& options);

}  // namespace fibertune
