// `fibertune train`: fine-tune a policy with the task loss alone or with a FiberTune variant
// (train/trainer.h). Settings come from TOML files and `--key=value` overrides
// (train/train_config.h); with --nproc-per-node > 1 the command starts one worker process per
// device (train/launch.h), each of which runs the same command as one data-parallel rank.
//
//   fibertune train --config configs/pi05_mini_pickplace.toml --train.output_dir=runs/ft
//   fibertune train --config run.toml --objective.variant=baseline --print-config
#include <fstream>
#include <iostream>
#include <iterator>
#include <memory>
#include <string>
#include <vector>

#include "bench/train_bench.h"
#include "commands.h"
#include "core/atomic_file.h"
#include "core/error.h"
#include "train/launch.h"
#include "train/train_config.h"
#include "train/trainer.h"

namespace fibertune::cli {
namespace {

struct TrainArgs {
  std::vector<std::string> configs;
  bool print_config = false;
  bool help_config = false;
  LaunchOptions launch;
};

// This process's arguments as the kernel has them (for run.json and the worker launch).
std::vector<std::string> own_command_line() {
  std::ifstream in("/proc/self/cmdline", std::ios::binary);
  const std::string all((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  std::vector<std::string> args;
  std::string current;
  for (char c : all) {
    if (c == '\0') {
      args.push_back(current);
      current.clear();
    } else {
      current += c;
    }
  }
  if (!current.empty()) args.push_back(current);
  return args;
}

// The extras CLI11 left over are the configuration overrides: `--key=value`, or `--key value`.
std::vector<ConfigSource> override_sources(const std::vector<std::string>& extras) {
  std::vector<ConfigSource> out;
  for (size_t i = 0; i < extras.size(); ++i) {
    const std::string& arg = extras[i];
    check(arg.starts_with("--") && arg.size() > 2, "train: unexpected argument '", arg,
          "' (settings are --key=value, e.g. --train.steps=100)");
    std::string assignment = arg.substr(2);
    if (assignment.find('=') == std::string::npos) {
      check(i + 1 < extras.size() && !extras[i + 1].starts_with("--"), "train: the setting '", arg,
            "' has no value (write --key=value)");
      assignment += "=" + extras[++i];
    }
    out.push_back({ConfigSource::Kind::kOverride, assignment});
  }
  return out;
}

void run_train(const TrainArgs& args, const std::vector<std::string>& extras) {
  if (args.help_config) {
    TrainOptions defaults;
    Config config;
    bind_train_options(config, defaults);
    std::cout << config.help();
    return;
  }
  // Files first, in order, then the overrides, in order: an override always wins.
  std::vector<ConfigSource> sources;
  for (const auto& file : args.configs) sources.push_back({ConfigSource::Kind::kFile, file});
  for (auto& s : override_sources(extras)) sources.push_back(std::move(s));
  TrainOptions options;
  Config config = resolve_train_options(sources, options);
  if (args.print_config) {
    std::cout << config.to_toml();
    return;
  }
  if (args.launch.nproc_per_node > 1 && !is_launched_worker()) {
    const int status = launch_workers(args.launch, own_command_line());
    check(status == 0, "train: a worker exited with status ", status);
    return;
  }
  check(args.launch.nproc_per_node >= 1, "--nproc-per-node must be >= 1, got ", args.launch.nproc_per_node);
  options.command_line = own_command_line();
  const TrainResult result = train(options);
  std::cout << "trained " << result.steps_done << " steps"
            << (result.resumed_from > 0 ? " (resumed at step " + std::to_string(result.resumed_from) + ")" : "")
            << "; last checkpoint " << result.last_checkpoint.string() << "\n";
}

}  // namespace

void register_train(CLI::App& app, Action& action) {
  auto args = std::make_shared<TrainArgs>();
  auto* sub = app.add_subcommand("train", "Fine-tune a policy (baseline or FiberTune variant) on a dataset");
  sub->footer(
      "Settings: --config FILE (TOML, repeatable, applied in order) then --KEY=VALUE overrides, e.g.\n"
      "  --train.output_dir=runs/a --train.steps=6000 --objective.variant=baseline --train.preset=so101-pi05\n"
      "--help-config lists every key with its type, default and meaning.");
  sub->allow_extras();
  sub->add_option("--config", args->configs, "TOML config file (repeatable; later files win)")->type_name("FILE");
  sub->add_flag("--print-config", args->print_config, "print the resolved config as TOML and exit");
  sub->add_flag("--help-config", args->help_config, "list every configuration key and exit");
  sub->add_option("--nproc-per-node", args->launch.nproc_per_node, "worker processes (devices) on this node")
      ->capture_default_str();
  sub->add_option("--nnodes", args->launch.nnodes, "nodes in the job")->capture_default_str();
  sub->add_option("--node-rank", args->launch.node_rank, "this node's rank")->capture_default_str();
  sub->add_option("--master-addr", args->launch.master_addr, "rendezvous host (node 0)")->capture_default_str();
  sub->add_option("--master-port", args->launch.master_port, "rendezvous port (0: a free one, single node)")
      ->capture_default_str();
  sub->callback([sub, args, &action] {
    if (sub->got_subcommand("bench")) return;
    const auto extras = sub->remaining();
    action = [args, extras] { run_train(*args, extras); };
  });

  struct BenchArgs {
    bench::TrainBenchOptions options;
    std::string json;
  };
  auto bench_args = std::make_shared<BenchArgs>();
  auto* b = sub->add_subcommand("bench", "Seconds per optimiser step, baseline vs FiberTune, per thread count");
  b->allow_extras(false);
  b->add_option("--batch", bench_args->options.batch_size, "samples per micro-batch")->capture_default_str();
  b->add_option("--accum", bench_args->options.grad_accum, "micro-batches per step")->capture_default_str();
  b->add_option("--adapter-hidden", bench_args->options.adapter_hidden, "fixed adapter width h")->capture_default_str();
  b->add_option("--steps", bench_args->options.steps, "timed steps per variant")->capture_default_str();
  b->add_option("--warmup", bench_args->options.warmup_steps, "untimed steps first")->capture_default_str();
  b->add_option("--threads-list", bench_args->options.threads, "thread counts to measure (0: the idle cores)")
      ->delimiter(',')
      ->capture_default_str();
  b->add_option("--busy-cores", bench_args->options.busy_cores,
                "also time every row beside this many processes spinning on a core each")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  b->add_option("--workers", bench_args->options.num_workers, "data.num_workers (0: the loader runs inline)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  b->add_option("--device", bench_args->options.device, "cpu, cuda or cuda:N")->capture_default_str();
  b->add_option("--dtype", bench_args->options.dtype, "policy precision: float32 or bfloat16 (CUDA)")
      ->check(CLI::IsMember({"float32", "bfloat16"}))
      ->capture_default_str();
  b->add_option("--json", bench_args->json, "also write the results as JSON to this file");
  b->callback([bench_args, &action] {
    action = [bench_args] {
      const auto result = bench::run_train_bench(bench_args->options);
      std::cout << bench::format_train_bench(result);
      if (!bench_args->json.empty()) write_file_atomically(bench_args->json, result.dump(2) + "\n");
    };
  });
}

}  // namespace fibertune::cli
