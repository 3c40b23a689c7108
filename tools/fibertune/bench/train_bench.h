// `fibertune train bench`: seconds per optimiser step of the real training loop (train/trainer.h)
// for the task loss alone (baseline) and with the FiberTune objective, side by side in one run
// and at each thread count, on a synthetic LeRobot dataset written to a temporary directory.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace fibertune::bench {

struct TrainBenchOptions {
  std::string policy = "pi05-tiny";
  std::string teacher = "radio-tiny";
  int64_t batch_size = 8;
  int64_t grad_accum = 1;
  int64_t adapter_hidden = 2048;      // the fixed adapter's width h (the paper's default)
  int64_t warmup_steps = 2;           // steps run before timing (allocator, first-touch)
  int64_t steps = 10;                 // timed steps per variant
  std::vector<int> threads = {1, 2};  // 0: configure_threads' choice, the cores left idle (nn/runtime.h)
  int busy_cores = 0;                 // > 0: every row again while this many processes spin on a core each
  int num_workers = 0;                // data.num_workers (0: the loader runs inline)
  std::string device = "cpu";         // train.device
  std::string dtype = "float32";      // policy.dtype (bfloat16 on CUDA)
  std::filesystem::path work_dir;     // empty: a fresh directory under the system temp dir
};

// Runs every (threads, variant) pair, the variants interleaved per thread count, and returns
// {"rows": [{threads, threads_used, variant, busy_cores, median_step_s, mean_step_s, samples_per_s, peak_bytes}],
// "ratios": [...], "loader_batch_s": ...}. The step time includes the data loader (inline with 0
// workers), identical for both variants; loader_batch_s measures that share alone. With
// busy_cores, each pair also runs beside that many spinning processes (a machine where other work
// holds cores) and "ratios" gives the slowdown, busy / quiet.
nlohmann::json run_train_bench(const TrainBenchOptions& options);

// A human-readable table of run_train_bench's result.
std::string format_train_bench(const nlohmann::json& result);

}  // namespace fibertune::bench
