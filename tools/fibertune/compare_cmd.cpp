// `fibertune compare`: the controlled experiment of `fibertune demo` (experiment.h) over several
// arms and seeds, with pooled rates, seed-clustered paired differences and the report.
#include <string>

#include "commands.h"
#include "experiment.h"

namespace fibertune::cli {

void register_compare(CLI::App& app, Action& action) {
  static experiment::Options options;
  static std::string variants = "baseline,fibertune,residual_rank,fibertune:10x";
  options.command = "compare";
  options.out = "fibertune-compare";
  options.seeds = 8;
  auto* c = app.add_subcommand(
      "compare", "Fine-tune the shipped base with several objective variants over several seeds and compare them");
  experiment::add_options(*c, options);
  c->add_option("--config", options.config,
                "Fine-tuning config (default: the built-in configs/pi05_mini_pickplace.toml); dataset, base, "
                "teacher, variant, seeds and steps are set per run");
  c->add_option("--variants", variants,
                "Arms, comma-separated objective variants; VARIANT:<k>x scales both aux coefficients by k "
                "(baseline is required: every difference is taken against it)")
      ->capture_default_str();
  c->add_option("--seeds", options.seeds, "Seeds per arm (fine-tuning noise, data order and evaluation episodes)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  c->add_option("--jobs", options.jobs, "Single-thread child processes at once (0: the machine's cores)")
      ->capture_default_str();
  c->callback([&action] {
    action = [] {
      options.arms = experiment::parse_arms(variants);
      experiment::run(options);
    };
  });
}

}  // namespace fibertune::cli
