// `fibertune demo`: the embedded benchmark end to end on a CPU (paper Section 4.3 at toy scale),
// one seed of the controlled experiment (experiment.h) with two arms. The shipped base policy
// (assets/pi05_mini_sim_base: pi05-mini pretrained on every block colour in the standard layout)
// is fine-tuned on a narrower, new task, the mirrored layout with yellow, orange and purple
// blocks only, twice from the same start on the same batches: Baseline (task loss only) and
// FiberTune (Eq. 8, against the shipped tiny teacher assets/radio_tiny_sim.safetensors). Base
// and both arms are evaluated on the same paired trials of the three colours and the held-out
// green one and diagnosed (paper Table 3) on frames of every colour. `fibertune compare` runs
// the same experiment with more arms and seeds.
#include <string>
#include <vector>

#include "commands.h"
#include "core/error.h"

#if FIBERTUNE_HAVE_SIM
#include "experiment.h"
#endif

namespace fibertune::cli {
namespace {

struct DemoArgs {
  std::string out = "fibertune-demo";
  int64_t episodes = 60;
  int64_t steps = 0;
  int trials_per_color = 16;
  int distractors = 1;
  uint64_t seed = 0;
  bool quick = false;
  std::vector<std::string> sets;
  std::string base, teacher, renderer = "osmesa";
};

void run_demo(const DemoArgs& a) {
#if FIBERTUNE_HAVE_SIM
  experiment::Options o;
  o.command = "demo";
  o.out = a.out;
  o.arms = experiment::parse_arms("baseline,fibertune");
  o.episodes = a.episodes;
  o.steps = a.steps;
  o.trials_per_color = a.trials_per_color;
  o.distractors = a.distractors;
  o.seed = a.seed;
  o.quick = a.quick;
  o.sets = a.sets;
  o.base = a.base;
  o.teacher = a.teacher;
  o.renderer = a.renderer;
  experiment::run(o);
#else
  (void)a;
  fail("'fibertune demo' is not available: the pick-place benchmark was not built (MuJoCo or the GL ",
       "headers were not found at configure time; Debian: libmujoco-dev libosmesa6-dev libegl-dev)");
#endif
}

}  // namespace

void register_demo(CLI::App& app, Action& action) {
  static DemoArgs args;
  auto* d = app.add_subcommand("demo", "Fine-tune the shipped base with Baseline and FiberTune and compare them");
  d->add_option("--out", args.out, "Output folder (reused and resumed when it exists)")->capture_default_str();
  d->add_option("--episodes", args.episodes, "Target demonstrations to record (colours in turn)")->capture_default_str();
  d->add_option("--steps", args.steps, "Optimiser steps per arm (0: the config's)")->capture_default_str();
  d->add_option("--trials-per-color", args.trials_per_color, "Evaluation trials per block colour")
      ->capture_default_str();
  d->add_option("--distractors", args.distractors, "Distractor cubes in the evaluation scenes")->capture_default_str();
  d->add_option("--seed", args.seed, "Base seed of the recorded and evaluated episodes")->capture_default_str();
  d->add_option("--set", args.sets, "Training override KEY=VALUE (repeatable), e.g. --set optim.lr=1e-4");
  d->add_option("--base", args.base, "Base policy folder (default: the shipped assets/pi05_mini_sim_base)");
  d->add_option("--teacher", args.teacher, "Teacher weights (default: the shipped assets/radio_tiny_sim.safetensors)");
  d->add_option("--renderer", args.renderer, "osmesa or egl")->capture_default_str();
  d->add_flag("--quick", args.quick, "A smoke run of every stage: 6 episodes, 20 steps, 1 trial per colour");
  d->require_subcommand(0, 1);
  register_demo_pretrain(*d, action);
  d->callback([&action, d] {
    if (d->get_subcommands().empty()) action = [] { run_demo(args); };
  });
}

}  // namespace fibertune::cli
