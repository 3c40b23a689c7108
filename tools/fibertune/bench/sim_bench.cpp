#include "bench/sim_bench.h"

#include <chrono>
#include <cstdlib>
#include <iostream>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "core/atomic_file.h"
#include "core/error.h"
#include "eval/expert_policy.h"
#include "eval/runner.h"
#include "sim/expert.h"
#include "sim/pickplace_env.h"

namespace fibertune {
namespace {

struct Timing {
  int64_t steps = 0;
  double seconds = 0;
  double steps_per_second() const { return seconds > 0 ? steps / seconds : 0; }
};

// Expert episodes with paired seeds; only the step() calls are timed (the expert's planning is
// not part of the environment's cost).
Timing time_episodes(sim::PickPlaceEnv& env, int episodes) {
  sim::ScriptedExpert expert;
  Timing t;
  for (int e = 0; e < episodes; ++e) {
    const uint64_t seed = eval::trial_seed(12345, "bench", e);
    env.set_condition(env.conditions()[static_cast<size_t>(e) % 3]);
    expert.reset(seed);
    eval::Observation obs = env.reset(seed);
    eval::StepResult r;
    while (!r.done) {
      const auto a = expert.plan(obs, 1)[0];
      const auto start = std::chrono::steady_clock::now();
      r = env.step(a);
      t.seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
      ++t.steps;
      obs = std::move(r.observation);
    }
  }
  return t;
}

}  // namespace

void run_sim_bench(const SimBenchOptions& o) {
  check(o.episodes >= 1, "sim bench: --episodes must be >= 1");
  // One core: llvmpipe rasterises in the calling thread when LP_NUM_THREADS=0 (set before the
  // GL library loads; a user's own setting wins).
  setenv("LP_NUM_THREADS", "0", 0);
  sim::PickPlaceOptions opts;
  opts.scene.image_width = opts.scene.image_height = o.image_size;
  opts.renderer = sim::parse_gl_backend(o.renderer);

  opts.render = false;
  sim::PickPlaceEnv physics_env(opts);
  const Timing physics = time_episodes(physics_env, o.episodes);

  opts.render = true;
  sim::PickPlaceEnv env(opts);
  const Timing rendered = time_episodes(env, o.episodes);

  // Render cost alone: both cameras on a fixed state.
  env.reset(1);
  const int frames = 200;
  const auto start = std::chrono::steady_clock::now();
  for (int i = 0; i < frames / 2; ++i) {
    env.render("front");
    env.render("wrist");
  }
  const double per_frame_ms =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count() / frames;

  const double sps = rendered.steps_per_second();
  fmt::print(
      "sim bench: {} expert episodes per configuration, {}x{} cameras, renderer {}, "
      "LP_NUM_THREADS={}\n",
      o.episodes, o.image_size, o.image_size, o.renderer, std::getenv("LP_NUM_THREADS"));
  fmt::print("  physics only            {:9.1f} control steps/s  ({} steps)\n", physics.steps_per_second(),
             static_cast<long long>(physics.steps));
  fmt::print(
      "  physics + 2 cameras     {:9.1f} control steps/s  ({:.2f}x real time at {:.0f} Hz; "
      "target >= 60)\n",
      sps, sps / env.control_hz(), env.control_hz());
  fmt::print("  one camera frame        {:9.2f} ms (render + read back)\n", per_frame_ms);
  fmt::print("  rendering share of a step: {:.0f}%\n", 100.0 * (1 - sps / physics.steps_per_second()));

  nlohmann::json j = {{"episodes", o.episodes},           {"image_size", o.image_size},
                      {"renderer", o.renderer},           {"physics_steps_per_second", physics.steps_per_second()},
                      {"rendered_steps_per_second", sps}, {"real_time_factor", sps / env.control_hz()},
                      {"frame_ms", per_frame_ms}};
  if (o.trials_per_color > 0) {
    opts.render = false;
    sim::PickPlaceEnv eval_env(opts);
    eval::ExpertPolicy expert;
    eval::RunnerOptions ro;
    ro.conditions = {"yellow", "orange", "purple", "green"};
    ro.held_out = {"green"};
    ro.trials_per_condition = o.trials_per_color;
    const auto report = eval::run_evaluation(eval_env, expert, ro);
    fmt::print("\nexpert, {} trials per colour:\n{}", o.trials_per_color, report.table());
    j["expert"] = report.to_json();
  }
  if (!o.json_path.empty()) write_file_atomically(o.json_path, j.dump(2) + "\n");
}

}  // namespace fibertune
