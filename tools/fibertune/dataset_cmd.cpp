// `fibertune dataset ...`: robot datasets. info, get, verify and stats work on LeRobot v3.0 and
// v2.1 datasets; convert lives in dataset_convert_cmd.cpp; bench measures the camera pipeline.
#include <iostream>
#include <string>

#include <nlohmann/json.hpp>

#include "bench/video_bench.h"
#include "commands.h"
#include "core/error.h"
#include "core/shape_text.h"
#include "data/lerobot/dataset.h"
#include "data/lerobot/verify.h"

namespace fibertune::cli {
namespace {

using Json = nlohmann::json;

struct DatasetArgs {
  std::string dir;
  int64_t index = 0;
  bool json = false;
};

Json tensor_json(const torch::Tensor& t) {
  const auto x = t.to(torch::kDouble).contiguous();
  if (x.dim() == 0) return x.item<double>();
  Json out = Json::array();
  for (int64_t i = 0; i < x.size(0); ++i) out.push_back(tensor_json(x[i]));
  return out;
}

void run_info(const DatasetArgs& args) {
  const auto ds = LeRobotDataset::open(args.dir);
  const auto& info = ds->info();
  const std::string version = info.version == LeRobotVersion::kV30 ? "v3.0" : "v2.1";
  if (args.json) {
    Json features = Json::object();
    for (const auto& f : info.features) features[f.key] = {{"dtype", feature_type_name(f.type)}, {"shape", f.shape}};
    const Json out = {{"codebase_version", version},    {"robot_type", info.robot_type}, {"fps", info.fps},
                      {"episodes", ds->num_episodes()}, {"frames", ds->num_frames()},    {"features", features},
                      {"cameras", ds->camera_keys()},   {"tasks", ds->tasks()}};
    std::cout << out.dump() << "\n";
    return;
  }
  std::cout << "dataset: " << args.dir << "\n"
            << "codebase_version: " << version << "\n"
            << "robot_type: " << (info.robot_type.empty() ? "-" : info.robot_type) << "\n"
            << "fps: " << info.fps << "\n"
            << "episodes: " << ds->num_episodes() << "\n"
            << "frames: " << ds->num_frames() << "\n"
            << "features:\n";
  size_t width = 0;
  for (const auto& f : info.features) width = std::max(width, f.key.size());
  for (const auto& f : info.features) {
    std::string line = "  " + f.key + std::string(width - f.key.size() + 2, ' ') + feature_type_name(f.type);
    line += std::string(line.size() < width + 12 ? width + 12 - line.size() : 1, ' ') + shape_text(f.shape);
    if (f.type == FeatureType::kVideo && f.info.is_object() && f.info.contains("video.codec"))
      line += "  " + f.info["video.codec"].get<std::string>();
    std::cout << line << "\n";
  }
  std::cout << "tasks: " << ds->tasks().size() << "\n";
  for (size_t i = 0; i < ds->tasks().size(); ++i) std::cout << "  " << i << ": " << ds->tasks()[i] << "\n";
}

void run_get(const DatasetArgs& args) {
  const auto ds = LeRobotDataset::open(args.dir);
  const auto cameras = ds->camera_keys();
  const auto s = ds->get(args.index, {}, cameras);
  Json out = {{"index", s.index},
              {"episode_index", s.episode_index},
              {"frame_index", s.frame_index},
              {"timestamp", s.timestamp},
              {"task", s.task}};
  for (const auto& [key, t] : s.features) out[key] = tensor_json(t.reshape({-1}));
  for (const auto& [key, frame] : s.cameras) {
    // The picture itself would swamp the output: its shape and per-channel mean identify it.
    const auto mean = frame.to(torch::kDouble).mean(std::vector<int64_t>{0, 1});
    out[key] = Json{{"shape", Json(frame.sizes().vec())}, {"mean", tensor_json(mean)}};
  }
  std::cout << (args.json ? out.dump() : out.dump(2)) << "\n";
}

void run_verify(const DatasetArgs& args) {
  const auto report = verify_lerobot_dataset(args.dir);
  if (!report.ok()) {
    for (const auto& p : report.problems) std::cout << "problem: " << p << "\n";
    std::cout.flush();
    fail(args.dir, ": verify found ", report.problems.size(), report.problems.size() == 1 ? " problem" : " problems");
  }
  std::cout << "ok: " << args.dir << ": " << report.episodes << " episodes, " << report.frames << " frames, "
            << report.data_files << " data files, " << report.video_files << " video files, "
            << report.video_frames_decoded << " video frames decoded"
            << (report.image_frames_decoded ? ", " + std::to_string(report.image_frames_decoded) + " images decoded"
                                            : "")
            << "\n";
}

void run_stats(const DatasetArgs& args) {
  const auto ds = LeRobotDataset::open(args.dir);
  const auto stats = compute_dataset_stats(*ds);
  const auto path = ds->root() / "meta" / "stats.json";
  write_stats_json(path, stats);  // atomically: a reader sees the old file or the new one
  std::cout << "wrote " << path.string() << " (" << stats.size() << " features, " << ds->num_episodes()
            << " episodes)\n";
}

}  // namespace

void register_dataset(CLI::App& app, Action& action) {
  auto* dataset = app.add_subcommand("dataset", "Inspect, verify, convert and benchmark robot datasets");
  dataset->require_subcommand(1);

  static VideoBenchOptions bench;
  auto* b = dataset->add_subcommand(
      "bench", "Camera pipeline (decode + pi0.5 resize-with-pad + [-1, 1]) against PyAV, same files, same run");
  b->add_option("--cameras", bench.cameras, "Video files, one per camera")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  b->add_option("--frames", bench.frames, "Frames per camera")->check(CLI::PositiveNumber)->capture_default_str();
  b->add_option("--size", bench.size, "Frame width and height (even)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  b->add_option("--python", bench.python, "Python interpreter with PyAV")->capture_default_str();
  b->add_option("--workers", bench.workers,
                "Loader-style worker threads, each with a single-threaded decoder (0: one per hardware thread)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  b->add_option("--json", bench.json_path, "Also write the results as JSON to this file");
  b->callback([&action] { action = [] { run_video_bench(bench); }; });

  static DatasetArgs args;
  auto* info = dataset->add_subcommand("info", "Summary: version, fps, episodes, frames, features, tasks");
  info->add_option("dir", args.dir, "LeRobot dataset folder (v3.0 or v2.1)")->required();
  info->add_flag("--json", args.json, "One JSON object instead of text");
  info->callback([&action] { action = [] { run_info(args); }; });

  auto* get = dataset->add_subcommand("get", "One frame: numbers, task, and each camera's shape and mean");
  get->add_option("dir", args.dir, "LeRobot dataset folder (v3.0 or v2.1)")->required();
  get->add_option("index", args.index, "Global frame index")->required();
  get->add_flag("--json", args.json, "Exactly one JSON object on one line");
  get->callback([&action] { action = [] { run_get(args); }; });

  auto* verify = dataset->add_subcommand("verify", "Check every file, index, timestamp and frame");
  verify->add_option("dir", args.dir, "LeRobot dataset folder (v3.0 or v2.1)")->required();
  verify->callback([&action] { action = [] { run_verify(args); }; });

  register_dataset_convert(*dataset, action);

  auto* stats = dataset->add_subcommand("stats", "Recompute meta/stats.json (atomically)");
  stats->add_option("dir", args.dir, "LeRobot dataset folder (v3.0 or v2.1)")->required();
  stats->callback([&action] { action = [] { run_stats(args); }; });
}

}  // namespace fibertune::cli
