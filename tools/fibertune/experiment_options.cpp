// The command-line options of the experiment (`demo`, `compare`), and its entry point when the
// pick-place benchmark was not built.
#include "experiment.h"

#include <algorithm>
#include <map>
#include <set>

#include <fmt/format.h>

#include "core/error.h"
#include "objective/variant.h"

namespace fibertune::cli::experiment {
namespace {

std::string variant_label(const std::string& v) {
  static const std::map<std::string, std::string> labels = {{"baseline", "Baseline"},
                                                            {"fibertune", "FiberTune"},
                                                            {"residual_rank", "Rank only (R_pf)"},
                                                            {"residual_align", "Align only (R_pf)"},
                                                            {"full_token_align", "Full-token align"},
                                                            {"full_token_align_rank", "Full-token align + rank"}};
  const auto it = labels.find(v);
  return it == labels.end() ? v : it->second;
}

}  // namespace

std::vector<Arm> parse_arms(const std::string& list) {
  std::vector<Arm> arms;
  std::set<std::string> keys;
  size_t start = 0;
  while (start <= list.size()) {
    const size_t end = std::min(list.find(',', start), list.size());
    const std::string item = list.substr(start, end - start);
    start = end + 1;
    if (item.empty()) continue;
    Arm arm;
    const size_t colon = item.find(':');
    arm.variant = item.substr(0, colon);
    parse_variant(arm.variant);  // throws naming the valid variants
    if (colon != std::string::npos) {
      std::string factor = item.substr(colon + 1);
      check(!factor.empty() && factor.back() == 'x', "arms: '", item, "': expected VARIANT or VARIANT:<factor>x");
      factor.pop_back();
      size_t used = 0;
      try {
        arm.aux_scale = std::stod(factor, &used);
      } catch (const std::exception&) {
        used = 0;
      }
      check(used == factor.size() && arm.aux_scale > 0, "arms: '", item, "': the factor must be a positive number");
      check(arm.variant != "baseline", "arms: '", item, "': Baseline has no aux terms to scale");
    }
    const std::string factor = fmt::format("{:g}", arm.aux_scale);
    arm.key = arm.aux_scale == 1 ? arm.variant : arm.variant + "_" + factor + "x";
    arm.label = variant_label(arm.variant) + (arm.aux_scale == 1 ? "" : " " + factor + "x");
    check(keys.insert(arm.key).second, "arms: '", arm.key, "' is listed twice");
    arms.push_back(arm);
  }
  check(keys.count("baseline"), "arms: 'baseline' must be among the arms (every difference is taken against it)");
  check(arms.size() >= 2, "arms: at least two arms are needed, got '", list, "'");
  return arms;
}

void add_options(CLI::App& c, Options& o) {
  c.add_option("--out", o.out, "Output folder (reused and resumed when it exists)")->capture_default_str();
  c.add_option("--episodes", o.episodes, "Target demonstrations to record (colours in turn)")->capture_default_str();
  c.add_option("--steps", o.steps, "Optimiser steps per run (0: the config's)")->capture_default_str();
  c.add_option("--trials-per-color", o.trials_per_color, "Evaluation trials per block colour (and seed)")
      ->capture_default_str();
  c.add_option("--distractors", o.distractors, "Distractor cubes in the evaluation scenes")->capture_default_str();
  c.add_option("--seed", o.seed, "Base seed of the recorded and evaluated episodes")->capture_default_str();
  c.add_option("--set", o.sets, "Training override KEY=VALUE (repeatable), e.g. --set optim.lr=1e-4");
  c.add_option("--base", o.base, "Base policy folder (default: the shipped assets/pi05_mini_sim_base)");
  c.add_option("--teacher", o.teacher, "Teacher weights (default: the shipped assets/radio_tiny_sim.safetensors)");
  c.add_option("--renderer", o.renderer, "osmesa or egl")->capture_default_str();
  c.add_flag("--quick", o.quick, "A smoke run of every stage: 6 episodes, 20 steps, 1 trial per colour");
}

#if !FIBERTUNE_HAVE_SIM
void run(Options o) {
  fail("'fibertune ", o.command, "' is not available: the pick-place benchmark was not built (MuJoCo or the GL ",
       "headers were not found at configure time; Debian: libmujoco-dev libosmesa6-dev libegl-dev)");
}
#endif

}  // namespace fibertune::cli::experiment
