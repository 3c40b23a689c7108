#include "synthetic_video.h"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <string>

namespace fibertune::testing {
namespace {

constexpr int kMarkerBits = 8;
constexpr int kMarkerRows = 16;

uint8_t to_byte(double value) { return static_cast<uint8_t>(std::lround(std::clamp(value, 0.0, 255.0))); }

// Removes the shared videos when the test program exits.
struct SharedDir {
  SharedDir()
      : path(std::filesystem::temp_directory_path() / ("fibertune_video_shared_" + std::to_string(::getpid()))) {
    std::filesystem::remove_all(path);
    std::filesystem::create_directories(path);
  }
  ~SharedDir() {
    std::error_code ignored;
    std::filesystem::remove_all(path, ignored);
  }
  std::filesystem::path path;
};

SharedVideo make_shared_video(const std::string& name, int frames, const video::WriterOptions& options) {
  static SharedDir dir;
  SharedVideo video{dir.path / name, 96, 96, options.fps, frames};
  write_synthetic_video(video.path, video.width, video.height, video.frames, options);
  return video;
}

}  // namespace

std::vector<uint8_t> synthetic_frame(int width, int height, int index) {
  constexpr double kTwoPi = 2 * std::numbers::pi;
  std::vector<uint8_t> rgb(static_cast<size_t>(width) * height * 3);
  // A bright blob moving right and down; soft-edged, because hard colour edges lose several
  // dB to the halved chroma resolution of yuv420p before any coding loss.
  const double blob_x = 10 + std::fmod(1.5 * index, width - 20.0);
  const double blob_y = 10 + index % 16;
  const int marker_top = height - kMarkerRows;
  const int block_width = std::max(1, width / kMarkerBits);
  for (int y = 0; y < height; ++y) {
    for (int x = 0; x < width; ++x) {
      uint8_t* pixel = &rgb[(static_cast<size_t>(y) * width + x) * 3];
      if (y >= marker_top) {
        const int bit = std::min(x / block_width, kMarkerBits - 1);
        const uint8_t value = (index >> bit) & 1 ? 255 : 0;
        pixel[0] = pixel[1] = pixel[2] = value;
        continue;
      }
      const double r2 = (x - blob_x) * (x - blob_x) + (y - blob_y) * (y - blob_y);
      const double blob = std::exp(-r2 / (2 * 6.0 * 6.0));
      const double background[3] = {
          128 + 80 * std::sin(kTwoPi * (x + 2 * index) / 96.0),
          128 + 80 * std::cos(kTwoPi * (y + index) / 128.0),
          128 + 60 * std::sin(kTwoPi * (x + y - 3 * index) / 160.0),
      };
      for (int c = 0; c < 3; ++c) pixel[c] = to_byte(background[c] + (230 - background[c]) * blob);
    }
  }
  return rgb;
}

int read_marker(std::span<const uint8_t> rgb, int width, int height) {
  const int block_width = std::max(1, width / kMarkerBits);
  int index = 0;
  for (int bit = 0; bit < kMarkerBits; ++bit) {
    // The middle of the block, away from the ringing at its edges.
    double sum = 0;
    int count = 0;
    for (int y = height - kMarkerRows + 4; y < height - 4; ++y) {
      for (int x = bit * block_width + 3; x < (bit + 1) * block_width - 3; ++x) {
        const uint8_t* pixel = &rgb[(static_cast<size_t>(y) * width + x) * 3];
        sum += pixel[0] + pixel[1] + pixel[2];
        count += 3;
      }
    }
    if (sum / count > 128) index |= 1 << bit;
  }
  return index;
}

double psnr(std::span<const uint8_t> a, std::span<const uint8_t> b) {
  double squared_error = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    const double d = static_cast<double>(a[i]) - b[i];
    squared_error += d * d;
  }
  if (squared_error == 0) return std::numeric_limits<double>::infinity();
  const double mse = squared_error / static_cast<double>(a.size());
  return 10 * std::log10(255.0 * 255.0 / mse);
}

void write_synthetic_video(const std::filesystem::path& path, int width, int height, int count,
                           const video::WriterOptions& options) {
  video::Writer writer(path, width, height, options);
  for (int i = 0; i < count; ++i) writer.write(synthetic_frame(width, height, i));
  writer.close();
}

const SharedVideo& av1_video() {
  static const SharedVideo video = make_shared_video("av1.mp4", kEpisodes * kEpisodeFrames, video::WriterOptions{});
  return video;
}

const SharedVideo& h264_video() {
  static const SharedVideo video = make_shared_video("h264.mp4", 48, video::WriterOptions{.encoder = "libx264"});
  return video;
}

}  // namespace fibertune::testing
