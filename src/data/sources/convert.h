// Converting a source of episodes (LIBERO, CALVIN, LeRobot v2.1) into a LeRobot v3.0
// dataset with LeRobotWriter: the engine of `fibertune dataset convert`.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <string_view>

#include "data/lerobot/writer.h"
#include "data/sources/episode_source.h"

namespace fibertune {

// Opens the source `format` ("libero", "calvin" or "lerobot-v2.1") at `path` with default
// options. Throws fibertune::Error on an unknown format (listing the known ones) or with the
// source's own error.
std::unique_ptr<EpisodeSource> open_episode_source(std::string_view format, const std::filesystem::path& path);

struct ConvertOptions {
  std::optional<double> fps;  // unset: the source's fps()
  int64_t max_episodes = -1;  // < 0: all
  // How cameras are stored: kVideo or kImage (PNG in the data files); unset: as the source has them.
  std::optional<FeatureType> camera_type;
  // Writer settings; fps and robot_type are filled from the fields above and the source.
  LeRobotWriterOptions writer;
};

struct ConvertReport {
  int64_t episodes = 0;
  int64_t frames = 0;
  std::string encoder;  // the video encoder used
};

// Called after each episode: (episodes done, episodes to do, frames so far, the source's
// describe() of the episode just written).
using ConvertProgress = std::function<void(int64_t, int64_t, int64_t, const std::string&)>;

// Writes the first max_episodes episodes of `source` to a new LeRobot v3.0 dataset at `out`.
// The dataset appears atomically (LeRobotWriter); on any error nothing is left at `out`. A
// camera smaller than 64 pixels, which SVT-AV1 cannot encode, switches the default libsvtav1
// encoder to libx264 with a warning. Throws fibertune::Error naming the episode's source
// (file and object) on a read error, or the writer's error.
ConvertReport convert_to_lerobot(const EpisodeSource& source, const std::filesystem::path& out,
                                 const ConvertOptions& options, const ConvertProgress& progress = {});

}  // namespace fibertune
