// `fibertune compare`: the controlled experiment of `fibertune demo` (experiment.h) over several
// arms and seeds, with pooled rates, seed-clustered paired differences and the report.
#include <string>
#include <vector>

#include "commands.h"
#include "core/error.h"

#if FIBERTUNE_HAVE_SIM
#include "experiment.h"
#endif

namespace fibertune::cli {
namespace {

struct CompareArgs {
  std::string out = "fibertune-compare";
  std::string config;
  std::string variants = "baseline,fibertune,residual_rank,fibertune:10x";
  int seeds = 8;
  int64_t episodes = 60;
  int64_t steps = 0;
  int trials_per_color = 16;
  int distractors = 1;
  uint64_t seed = 0;
  int jobs = 0;
  bool quick = false;
  std::vector<std::string> sets;
  std::string base, teacher, renderer = "osmesa";
};

void run_compare(const CompareArgs& a) {
#if FIBERTUNE_HAVE_SIM
  experiment::Options o;
  o.command = "compare";
  o.out = a.out;
  o.config = a.config;
  o.arms = experiment::parse_arms(a.variants);
  o.seeds = a.seeds;
  o.episodes = a.episodes;
  o.steps = a.steps;
  o.trials_per_color = a.trials_per_color;
  o.distractors = a.distractors;
  o.seed = a.seed;
  o.jobs = a.jobs;
  o.quick = a.quick;
  o.sets = a.sets;
  o.base = a.base;
  o.teacher = a.teacher;
  o.renderer = a.renderer;
  experiment::run(o);
#else
  (void)a;
  fail("'fibertune compare' is not available: the pick-place benchmark was not built (MuJoCo or the GL ",
       "headers were not found at configure time; Debian: libmujoco-dev libosmesa6-dev libegl-dev)");
#endif
}

}  // namespace

void register_compare(CLI::App& app, Action& action) {
  static CompareArgs args;
  auto* c = app.add_subcommand(
      "compare", "Fine-tune the shipped base with several objective variants over several seeds and compare them");
  c->add_option("--out", args.out, "Output folder (reused and resumed when it exists)")->capture_default_str();
  c->add_option("--config", args.config,
                "Fine-tuning config (default: the built-in configs/pi05_mini_pickplace.toml); dataset, base, "
                "teacher, variant, seeds and steps are set per run");
  c->add_option("--variants", args.variants,
                "Arms, comma-separated objective variants; VARIANT:<k>x scales both aux coefficients by k "
                "(baseline is required: every difference is taken against it)")
      ->capture_default_str();
  c->add_option("--seeds", args.seeds, "Seeds per arm (fine-tuning noise, data order and evaluation episodes)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  c->add_option("--episodes", args.episodes, "Target demonstrations to record (colours in turn)")->capture_default_str();
  c->add_option("--steps", args.steps, "Optimiser steps per run (0: the config's)")->capture_default_str();
  c->add_option("--trials-per-color", args.trials_per_color, "Evaluation trials per block colour and seed")
      ->capture_default_str();
  c->add_option("--distractors", args.distractors, "Distractor cubes in the evaluation scenes")->capture_default_str();
  c->add_option("--seed", args.seed, "Base seed of the recorded and evaluated episodes")->capture_default_str();
  c->add_option("--jobs", args.jobs, "Single-thread child processes at once (0: the machine's cores)")
      ->capture_default_str();
  c->add_option("--set", args.sets, "Training override KEY=VALUE (repeatable), e.g. --set optim.lr=1e-4");
  c->add_option("--base", args.base, "Base policy folder (default: the shipped assets/pi05_mini_sim_base)");
  c->add_option("--teacher", args.teacher, "Teacher weights (default: the shipped assets/radio_tiny_sim.safetensors)");
  c->add_option("--renderer", args.renderer, "osmesa or egl")->capture_default_str();
  c->add_flag("--quick", args.quick, "A smoke run of every stage: 6 episodes, 20 steps, 1 trial per colour");
  c->callback([&action] { action = [] { run_compare(args); }; });
}

}  // namespace fibertune::cli
