// `fibertune eval`: evaluate a policy on the embedded pick-place benchmark with paired seeds,
// printing and writing per-colour and pooled contact / lift / success counts with Wilson 95%
// intervals (the paper's Table 2 layout). Only the scripted expert is available in this build:
// learned policies (--checkpoint) need the model and trainer layers.
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "commands.h"
#include "core/atomic_file.h"
#include "core/error.h"
#include "nn/runtime.h"

#if FIBERTUNE_HAVE_SIM
#include "eval/expert_policy.h"
#include "eval/runner.h"
#include "sim/pickplace_env.h"
#endif

namespace fibertune::cli {
namespace {

struct EvalArgs {
  std::string policy = "expert";
  std::string env = "pickplace";
  std::string checkpoint;
  int trials_per_color = 32;
  std::vector<std::string> colors = {"yellow", "orange", "purple", "green"};
  std::vector<std::string> held_out = {"green"};
  uint64_t seed = 0;
  int replan_steps = 5;
  int horizon = 10;
  int videos = 2;
  std::string out;
  int size = 128;
  int distractors = 0;
  std::string renderer = "osmesa";
  bool json = false;
};

void run_eval(const EvalArgs& a) {
  if (!a.checkpoint.empty() || a.policy != "expert")
    fail("only --policy expert is available in this build: learned policies (--checkpoint) ",
         "arrive with the model and trainer layers");
  check(a.env == "pickplace", "unknown --env '", a.env, "' (available: pickplace)");
#if FIBERTUNE_HAVE_SIM
  sim::PickPlaceOptions eo;
  eo.scene.image_width = eo.scene.image_height = a.size;
  eo.scene.num_distractors = a.distractors;
  eo.renderer = sim::parse_gl_backend(a.renderer);
  eo.render = false;  // the runner turns rendering on when the policy or a video needs it
  sim::PickPlaceEnv env(eo);
  check(a.horizon >= 1, "--horizon must be >= 1");
  eval::ExpertPolicy policy(a.horizon);
  eval::RunnerOptions ro;
  ro.conditions = a.colors;
  ro.held_out.clear();
  for (const auto& h : a.held_out)
    if (std::find(a.colors.begin(), a.colors.end(), h) != a.colors.end()) ro.held_out.push_back(h);
  ro.trials_per_condition = a.trials_per_color;
  ro.seed = a.seed;
  ro.replan_steps = a.replan_steps;
  if (!a.out.empty()) {
    ro.videos_per_condition = a.videos;
    ro.video_dir = std::filesystem::path(a.out) / "videos";
  }
  // A progress line rewritten in place on a terminal; in a log, one line at the end.
  ro.progress = [tty = ::isatty(STDERR_FILENO) == 1](int64_t done, int64_t total) {
    if (!tty && done != total) return;
    std::fprintf(stderr, "%seval: %lld/%lld trials%s", tty ? "\r" : "", static_cast<long long>(done),
                 static_cast<long long>(total), done == total ? "\n" : "");
  };
  const auto report = eval::run_evaluation(env, policy, ro, a.env);
  nlohmann::json j = report.to_json();
  j["provenance"] = {{"runtime", runtime_summary()},
                     {"config",
                      {{"policy", a.policy}, {"env", a.env}, {"trials_per_color", a.trials_per_color},
                       {"colors", a.colors}, {"held_out", ro.held_out}, {"seed", a.seed},
                       {"replan_steps", a.replan_steps}, {"horizon", a.horizon},
                       {"size", a.size}, {"distractors", a.distractors}, {"renderer", a.renderer},
                       {"control_hz", env.control_hz()}, {"max_steps", env.max_steps()}}}};
  if (!a.out.empty()) {
    std::filesystem::create_directories(a.out);
    write_file_atomically(std::filesystem::path(a.out) / "eval.json", j.dump(2) + "\n");
  }
  if (a.json) {
    std::cout << j.dump() << "\n";
  } else {
    std::cout << "policy " << report.policy << " on " << report.env << ", "
              << a.trials_per_color << " trials per colour, seed " << a.seed << "\n"
              << report.table();
  }
#else
  fail("'fibertune eval --env pickplace' is not available: the pick-place benchmark was not ",
       "built (MuJoCo or the GL headers were not found at configure time; Debian: ",
       "libmujoco-dev libosmesa6-dev libegl-dev)");
#endif
}

}  // namespace

void register_eval(CLI::App& app, Action& action) {
  static EvalArgs args;
  auto* e = app.add_subcommand(
      "eval", "Evaluate a policy on the embedded pick-place benchmark (only --policy expert in this build)");
  e->add_option("--policy", args.policy, "Policy: expert (learned policies via --checkpoint come later)")
      ->capture_default_str();
  e->add_option("--env", args.env, "Environment: pickplace")->capture_default_str();
  e->add_option("--checkpoint", args.checkpoint, "A fine-tuned policy (not available in this build)");
  e->add_option("--trials-per-color", args.trials_per_color, "Trials per block colour")
      ->check(CLI::PositiveNumber)->capture_default_str();
  e->add_option("--colors", args.colors, "Block colours, comma-separated")->delimiter(',')
      ->capture_default_str();
  e->add_option("--held-out", args.held_out, "Held-out (OOD) colours among --colors")
      ->delimiter(',')->capture_default_str();
  e->add_option("--seed", args.seed, "Base of the paired episode seeds")->capture_default_str();
  e->add_option("--replan-steps", args.replan_steps, "Actions executed per chunk before replanning")
      ->capture_default_str();
  e->add_option("--horizon", args.horizon, "Expert chunk length")->capture_default_str();
  e->add_option("--videos", args.videos, "Rollout videos saved per colour (with --out)")
      ->capture_default_str();
  e->add_option("--out", args.out, "Folder for eval.json and videos/");
  e->add_option("--size", args.size, "Camera width and height")->capture_default_str();
  e->add_option("--distractors", args.distractors, "Distractor cubes (0..4)")->capture_default_str();
  e->add_option("--renderer", args.renderer, "osmesa or egl")->capture_default_str();
  e->add_flag("--json", args.json, "Print the report as one JSON object");
  e->callback([&action] { action = [] { run_eval(args); }; });
}

}  // namespace fibertune::cli
