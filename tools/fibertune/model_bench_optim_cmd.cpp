// `fibertune model bench-optim`: the AdamW step (+ gradient clipping), ours against
// torch::optim::AdamW (bench/optim_bench.h).
#include "bench/optim_bench.h"
#include "commands.h"

namespace fibertune::cli {

void register_model_bench_optim(CLI::App& app, Action& action) {
  auto* model = app.get_subcommand("model");
  static OptimBenchOptions bench;
  auto* b = model->add_subcommand(
      "bench-optim", "Time the AdamW step with gradient clipping: ours (fused, foreach) vs torch::optim::AdamW");
  b->add_option("--config", bench.config, "pi0.5 config whose parameters form one set (\"\" skips it)")
      ->capture_default_str();
  b->add_option("--synthetic-millions", bench.synthetic_millions,
                "Size of the synthetic transformer-block set in millions of parameters (0 skips it)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  b->add_option("--dtype", bench.dtype, "Parameter and gradient dtype")
      ->check(CLI::IsMember({"float32", "bfloat16"}))
      ->capture_default_str();
  b->add_flag("!--no-clip", bench.clip, "Skip gradient clipping");
  b->add_option("--repeat", bench.repeat, "Timed steps per row (median reported)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  b->add_option("--json", bench.json_path, "Also write the results as JSON to this file");
  b->callback([&action] { action = [] { run_optim_bench(bench); }; });
}

}  // namespace fibertune::cli
