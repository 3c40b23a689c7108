// Synthetic videos for the video tests: smooth colour gradients and a grey square that move
// from frame to frame, and each frame's index written into a band of large black and white
// blocks that survive lossy compression, so a decoded frame tells which frame it is.
#pragma once

#include <cstdint>
#include <filesystem>
#include <span>
#include <vector>

#include "io/video/writer.h"

namespace fibertune::testing {

// The RGB (HWC) image of frame `index` (0 <= index < 256) at the given size.
std::vector<uint8_t> synthetic_frame(int width, int height, int index);

// The frame index that synthetic_frame wrote into `rgb`.
int read_marker(std::span<const uint8_t> rgb, int width, int height);

// Peak signal-to-noise ratio over all RGB bytes, in dB (infinity when equal).
double psnr(std::span<const uint8_t> a, std::span<const uint8_t> b);

// Encodes synthetic frames 0 .. count-1 into `path`.
void write_synthetic_video(const std::filesystem::path& path, int width, int height, int count,
                           const video::WriterOptions& options);

// A video encoded once per test program (in a directory removed at exit) and read by many
// tests.
struct SharedVideo {
  std::filesystem::path path;
  int width;
  int height;
  int fps;
  int frames;
};

// Episodes of this many frames, concatenated in one file as in LeRobot v3.0.
inline constexpr int kEpisodeFrames = 40;
inline constexpr int kEpisodes = 3;

// AV1 (libsvtav1, LeRobot's defaults: CRF 30, GOP 2), 96x96 at 30 fps, kEpisodes episodes.
const SharedVideo& av1_video();
// H.264 (libx264, CRF 23, GOP 2), 96x96 at 30 fps, 48 frames.
const SharedVideo& h264_video();

}  // namespace fibertune::testing
