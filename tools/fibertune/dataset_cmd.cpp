// `fibertune dataset ...`: robot datasets. The decode benchmark runs today; the dataset
// commands proper (info, get, verify, convert, stats) arrive with the LeRobot reader.
#include "bench/video_bench.h"
#include "commands.h"

namespace fibertune::cli {

void register_dataset(CLI::App& app, Action& action) {
  auto* dataset = app.add_subcommand("dataset", "Inspect, verify, convert and benchmark robot datasets");
  dataset->require_subcommand(1);

  static VideoBenchOptions bench;
  auto* b = dataset->add_subcommand(
      "bench", "Camera pipeline (decode + pi0.5 resize-with-pad + [-1, 1]) against PyAV, same files, same run");
  b->add_option("--cameras", bench.cameras, "Video files, one per camera")->check(CLI::PositiveNumber)->capture_default_str();
  b->add_option("--frames", bench.frames, "Frames per camera")->check(CLI::PositiveNumber)->capture_default_str();
  b->add_option("--size", bench.size, "Frame width and height (even)")->check(CLI::PositiveNumber)->capture_default_str();
  b->add_option("--python", bench.python, "Python interpreter with PyAV")->capture_default_str();
  b->add_option("--json", bench.json_path, "Also write the results as JSON to this file");
  b->callback([&action] { action = [] { run_video_bench(bench); }; });

  add_planned(*dataset, "info", "Summary: version, fps, episodes, frames, features, tasks", action);
  add_planned(*dataset, "get", "One frame as JSON", action);
  add_planned(*dataset, "verify", "Check every file, index, timestamp and frame", action);
  register_dataset_convert(*dataset, action);
  add_planned(*dataset, "stats", "Recompute meta/stats.json", action);
}

}  // namespace fibertune::cli
