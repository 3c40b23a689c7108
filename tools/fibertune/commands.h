// The `fibertune` command line: each file registers one subcommand tree on the app. A
// registration wires options to a settings struct and stores the action to run in `action`;
// main() runs it after parsing, so every error surfaces in one place.
#pragma once

#include <CLI/CLI.hpp>

#include <functional>
#include <string>

namespace fibertune::cli {

using Action = std::function<void()>;

void register_objective(CLI::App& app, Action& action);
void register_diagnose(CLI::App& app, Action& action);
void register_dataset(CLI::App& app, Action& action);
void register_model(CLI::App& app, Action& action);
// `model bench` (pi0.5 latency), added to the `model` subcommand (model_bench_cmd.cpp).
void register_model_bench(CLI::App& app, Action& action);
// `model bench-optim` (AdamW step), registered by register_model_bench (model_bench_optim_cmd.cpp).
void register_model_bench_optim(CLI::App& app, Action& action);
// `model dump` (model_dump_cmd.cpp): one pi0.5 pass on given inputs, for parity with LeRobot.
void register_model_dump(CLI::App& app, Action& action);
// `model config`: a config's every dimension as JSON (model_dump_cmd.cpp).
void register_model_config(CLI::App& app, Action& action);
void register_sim(CLI::App& app, Action& action);
void register_eval(CLI::App& app, Action& action);
void register_train(CLI::App& app, Action& action);
void register_export(CLI::App& app, Action& action);
void register_demo(CLI::App& app, Action& action);
void register_compare(CLI::App& app, Action& action);
// `demo pretrain`, a subcommand of `demo` (demo_pretrain_cmd.cpp).
void register_demo_pretrain(CLI::App& demo, Action& action);
void register_serve(CLI::App& app, Action& action);
void register_planned(CLI::App& app, Action& action);

// `dataset convert`, a subcommand of `dataset` (dataset_convert_cmd.cpp).
void register_dataset_convert(CLI::App& dataset, Action& action);

// A subcommand `name` of `parent` that is listed with --help but whose pipeline is not part of
// this build: running it fails with one line saying so.
void add_planned(CLI::App& parent, const std::string& name, const std::string& help, Action& action);

}  // namespace fibertune::cli
