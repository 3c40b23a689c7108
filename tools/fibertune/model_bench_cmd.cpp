// `fibertune model bench`: pi0.5 train-step and sampling latency (bench/model_bench.h).
#include "bench/model_bench.h"
#include "commands.h"
#include "core/error.h"

namespace fibertune::cli {

void register_model_bench(CLI::App& app, Action& action) {
  auto* model = app.get_subcommand("model");
  static ModelBenchOptions bench;
  auto* b = model->add_subcommand("bench", "Time the pi0.5 training step and sample_actions (random weights)");
  b->add_option("--config", bench.config,
                "Named config (pi05, pi05-tiny, pi05-mini) or a config JSON "
                "(`fibertune model config --help`)")
      ->capture_default_str();
  b->add_flag("--train-only", bench.train_only, "Time only the train row");
  b->add_option("--batch", bench.batch, "Batch size")->check(CLI::PositiveNumber)->capture_default_str();
  b->add_option("--cameras", bench.cameras, "Camera slots per sample")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  b->add_option("--repeat", bench.repeat, "Timed repeats per row (median reported)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  b->add_option("--device", bench.device, "cpu, cuda or cuda:N")->capture_default_str();
  b->add_option("--dtype", bench.dtype, "Policy precision: float32 or bfloat16")
      ->check(CLI::IsMember({"float32", "bfloat16"}))
      ->capture_default_str();
  b->add_option("--json", bench.json_path, "Also write the results as JSON to this file");
  b->callback([&action] { action = [] { run_model_bench(bench); }; });
  register_model_bench_optim(app, action);
}

}  // namespace fibertune::cli
