// `fibertune dataset convert`: LIBERO HDF5, CALVIN npz folders and LeRobot v2.1 datasets to
// LeRobot v3.0 (data/sources/convert.h does the work).
#include <chrono>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>

#include <fmt/format.h>

#include "commands.h"
#include "core/log.h"
#include "data/sources/calvin.h"
#include "data/sources/convert.h"
#include "data/sources/libero.h"

namespace fibertune::cli {
namespace {

struct ConvertSettings {
  std::string from;
  std::filesystem::path source;
  std::filesystem::path out;
  double fps = 0;  // 0: the source's
  int64_t max_episodes = -1;
  std::string encoder = "libsvtav1";
  std::string cameras;  // empty: as the source stores them
  int crf = -1;         // < 0: the encoder's default
  std::string robot_type;
  std::string calvin_actions = "rel_actions";
  bool calvin_no_language = false;
  LiberoOptions libero;
};

std::unique_ptr<EpisodeSource> open_source(const ConvertSettings& s) {
  if (s.from == "calvin") {
    CalvinOptions options;
    options.action_source = s.calvin_actions;
    options.use_language = !s.calvin_no_language;
    return std::make_unique<CalvinSource>(s.source, options);
  }
  if (s.from == "libero") return std::make_unique<LiberoSource>(s.source, s.libero);
  return open_episode_source(s.from, s.source);
}

void run_convert(const ConvertSettings& s) {
  const auto start = std::chrono::steady_clock::now();
  auto source = open_source(s);
  log_info("convert: ", s.from, " ", s.source.string(), ": ", source->num_episodes(), " episodes, ",
           source->features().size(), " features");
  ConvertOptions options;
  if (s.fps > 0) options.fps = s.fps;
  options.max_episodes = s.max_episodes;
  options.writer.robot_type = s.robot_type;
  options.writer.video.encoder = s.encoder;
  if (!s.cameras.empty()) options.camera_type = s.cameras == "image" ? FeatureType::kImage : FeatureType::kVideo;
  if (s.crf >= 0) options.writer.video.crf = s.crf;
  const auto progress = [](int64_t done, int64_t total, int64_t frames, const std::string& what) {
    log_info("convert: [", done, "/", total, "] ", frames, " frames; ", what);
  };
  const ConvertReport report = convert_to_lerobot(*source, s.out, options, progress);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  fmt::print("{}: LeRobot v3.0, {} episodes, {} frames, video {}, {:.1f} s\n", s.out.string(),
             static_cast<long long>(report.episodes), static_cast<long long>(report.frames), report.encoder, seconds);
}

}  // namespace

void register_dataset_convert(CLI::App& dataset, Action& action) {
  static ConvertSettings s;
  auto* c = dataset.add_subcommand("convert", "Convert LIBERO, CALVIN or LeRobot v2.1 to LeRobot v3.0");
  c->add_option("--from", s.from, "Source format")
      ->required()
      ->check(CLI::IsMember({"libero", "calvin", "lerobot-v2.1"}));
  c->add_option("source", s.source,
                "LIBERO: one .hdf5 file or a folder of them (one task per file); CALVIN: a split folder of "
                "episode_XXXXXXX.npz (e.g. task_D_D/training); LeRobot: the dataset root")
      ->required();
  c->add_option("--out", s.out, "New dataset folder (must not exist; written atomically)")->required();
  c->add_option("--fps", s.fps,
                "Frame rate to declare (default: LIBERO 10 as LeRobot's conversions, CALVIN 30, "
                "LeRobot: the source's)")
      ->check(CLI::PositiveNumber);
  c->add_option("--max-episodes", s.max_episodes, "Convert only the first N episodes")->check(CLI::PositiveNumber);
  c->add_option("--encoder", s.encoder, "Video encoder (libsvtav1 as LeRobot; libx264 for H.264)")
      ->capture_default_str();
  c->add_option("--cameras", s.cameras,
                "Store cameras as video or image (PNG in the data files, readable without FFmpeg); default: "
                "video, or as a LeRobot source has them")
      ->check(CLI::IsMember({"video", "image"}));
  c->add_option("--crf", s.crf, "Constant rate factor (default: the encoder's: 30 for SVT-AV1, 23 for x264)");
  c->add_option("--robot-type", s.robot_type, "robot_type for info.json (default: the source's, e.g. panda)");
  c->add_option("--calvin-actions", s.calvin_actions, "CALVIN array that becomes `action`")
      ->check(CLI::IsMember({"rel_actions", "actions"}))
      ->capture_default_str();
  c->add_option("--libero-image-key", s.libero.image_key, "LIBERO: key of the agentview camera")->capture_default_str();
  c->add_option("--libero-wrist-key", s.libero.wrist_key,
                "LIBERO: key of the wrist camera (physical-intelligence/libero: observation.images.wrist_image)")
      ->capture_default_str();
  c->add_flag("--calvin-no-language", s.calvin_no_language,
              "CALVIN: episodes from ep_start_end_ids.npy even when language annotations exist");
  c->callback([&action] { action = [] { run_convert(s); }; });
}

}  // namespace fibertune::cli
