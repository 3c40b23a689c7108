// `fibertune demo`: the embedded benchmark end to end on a CPU (paper Section 4.3 at toy scale),
// one seed of the controlled experiment (experiment.h) with two arms. The shipped base policy
// (assets/pi05_mini_sim_base: pi05-mini pretrained on every block colour in the standard layout)
// is fine-tuned on a narrower, new task, the near-box layout (the box 7 cm nearer the arm than
// the base ever saw it) with yellow, orange and purple blocks only, twice from the same start
// on the same batches: Baseline (task loss only) and FiberTune (Eq. 8, against the shipped
// tiny teacher assets/radio_tiny_sim.safetensors). Base
// and both arms are evaluated on the same paired trials of the three colours and the held-out
// green one and diagnosed (paper Table 3) on frames of every colour. `fibertune compare` runs
// the same experiment with more arms and seeds.
#include "commands.h"
#include "experiment.h"

namespace fibertune::cli {

void register_demo(CLI::App& app, Action& action) {
  static experiment::Options options;
  options.command = "demo";
  options.out = "fibertune-demo";
  auto* d = app.add_subcommand("demo", "Fine-tune the shipped base with Baseline and FiberTune and compare them");
  experiment::add_options(*d, options);
  d->require_subcommand(0, 1);
  register_demo_pretrain(*d, action);
  d->callback([&action, d] {
    if (!d->get_subcommands().empty()) return;
    action = [] {
      options.arms = experiment::parse_arms("baseline,fibertune");
      experiment::run(options);
    };
  });
}

}  // namespace fibertune::cli
