#include "data/sources/convert.h"

#include <algorithm>
#include <cmath>

#include "core/error.h"
#include "core/log.h"
#include "data/sources/calvin.h"
#include "data/sources/lerobot_v21.h"
#include "data/sources/libero.h"

namespace fibertune {

std::unique_ptr<EpisodeSource> open_episode_source(std::string_view format, const std::filesystem::path& path) {
  if (format == "libero") return std::make_unique<LiberoSource>(path);
  if (format == "calvin") return std::make_unique<CalvinSource>(path);
  if (format == "lerobot-v2.1" || format == "lerobot") return std::make_unique<LeRobotV21Source>(path);
  fail("unknown source format '", format, "' (known: libero, calvin, lerobot-v2.1)");
}

ConvertReport convert_to_lerobot(const EpisodeSource& source, const std::filesystem::path& out,
                                 const ConvertOptions& options, const ConvertProgress& progress) {
  LeRobotWriterOptions writer_options = options.writer;
  writer_options.fps = options.fps.value_or(source.fps());
  check(writer_options.fps > 0 && std::isfinite(writer_options.fps), "convert: fps must be positive, got ",
        writer_options.fps);
  if (writer_options.robot_type.empty()) writer_options.robot_type = source.robot_type();
  writer_options.video.fps = static_cast<int>(std::lround(writer_options.fps));
  std::vector<FeatureSpec> features = source.features();
  for (auto& f : features)
    if (f.is_visual() && options.camera_type) f.type = *options.camera_type;
  for (const auto& f : features) {
    if (f.type != FeatureType::kVideo) continue;
    // ref: SVT-AV1 refuses frames under 64x64 (the writer checks it too).
    if (writer_options.video.encoder == "libsvtav1" && (f.shape[0] < 64 || f.shape[1] < 64)) {
      log_warn("convert: camera '", f.key, "' is ", f.shape[1], "x", f.shape[0],
               ", below SVT-AV1's 64x64 minimum; encoding H.264 (libx264) instead");
      writer_options.video.encoder = "libx264";
      writer_options.video.crf.reset();
      writer_options.video.preset.clear();
    }
  }
  const int64_t total =
      options.max_episodes < 0 ? source.num_episodes() : std::min(options.max_episodes, source.num_episodes());
  check(total > 0, "convert: nothing to convert (", source.num_episodes(), " episodes, --max-episodes ",
        options.max_episodes, ")");
  LeRobotWriter writer(out, features, writer_options);
  ConvertReport report;
  report.encoder = writer_options.video.encoder;
  for (int64_t i = 0; i < total; ++i) {
    const Episode episode = source.read_episode(i);
    try {
      writer.add_episode(episode);
    } catch (const Error& e) {
      fail(source.describe(i), ": ", e.what());
    }
    report.frames += episode.length();
    report.episodes = i + 1;
    if (progress) progress(i + 1, total, report.frames, source.describe(i));
  }
  writer.finish();
  return report;
}

}  // namespace fibertune
