// The stages `fibertune demo pretrain` runs in process (recording demonstrations, training from
// a config file with overrides) and the child-process
// pool that it and the experiment of `demo` / `compare` (experiment.h) run side by side. Each
// stage resumes: a finished dataset is reused, training continues from its last checkpoint.
// Only built with the simulator.
#pragma once

#include <chrono>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "eval/runner.h"
#include "sim/pickplace_env.h"
#include "sim/recorder.h"
#include "train/trainer.h"

namespace fibertune::cli::demo {

double seconds_since(std::chrono::steady_clock::time_point start);

// A progress line rewritten in place on a terminal; in a log, only the last one.
std::function<void(int64_t, int64_t)> progress_line(const std::string& what);

// The default palette's colour names, in palette order (green included).
const std::vector<std::string>& palette_names();

// "a,b,c": a list as one comma-separated command-line value.
std::string comma_joined(const std::vector<std::string>& items);

// The JSON object in `path`, or an empty object when the file does not exist. Throws
// fibertune::Error naming the file when it is not JSON.
nlohmann::json read_json_or_empty(const std::filesystem::path& path);

// How the embedded benchmark executes a policy's action chunks, in every evaluation of `demo`,
// `compare` and `demo pretrain`: queried every kReplanSteps steps, each step's action the
// temporal ensemble (ACT's, eval/temporal_ensemble.h) of every chunk covering it with
// coefficient kTemporalEnsemble. Executing the newest chunk alone dithers: each query draws new
// flow noise and consecutive samples disagree about the approach (on the base's 80-trial
// protocol, 30/80 successes against 55/80 ensembled; docs/embedded_benchmark.md section 9).
inline constexpr int kReplanSteps = 5;
inline constexpr double kTemporalEnsemble = 0.01;  // ACT's default: nearly uniform weights
// The `fibertune eval` arguments that select this execution.
std::vector<std::string> execution_args();

// Records `options` into options.out unless a finished dataset is already there.
void record_stage(sim::RecordOptions options);

// Trains the config `config` with `overrides` (KEY=VALUE, in order) and returns the result.
TrainResult train_stage(const std::filesystem::path& config, const std::vector<std::string>& overrides,
                        const std::string& label);

// One child process of run_parallel: `fibertune ARGS...` (this executable), its stdout and
// stderr appended to `log`.
struct Child {
  std::string label;
  std::vector<std::string> args;
  std::filesystem::path log;
};

// Runs the children, at most `max_running` at once (0: all at once; the demo's arms on their own
// cores), and waits for all of them, printing a line as each finishes. After a failure no new
// child starts. Lines start with `command`. Throws fibertune::Error naming the first child that
// failed and its log.
void run_parallel(const std::vector<Child>& children, int max_running = 0, const std::string& command = "demo");

}  // namespace fibertune::cli::demo
