// A minimal PNG reader for tests that look at screenshots: 8-bit greyscale, RGB or RGBA,
// non-interlaced (what headless Chromium writes), decoded to RGB. Not a general decoder.
#pragma once

#include <cstdint>
#include <filesystem>
#include <vector>

namespace fibertune::testing {

struct RgbImage {
  int width = 0, height = 0;
  std::vector<uint8_t> rgb;  // [height, width, 3]
  const uint8_t* at(int x, int y) const { return &rgb[(static_cast<size_t>(y) * width + x) * 3]; }
};

// Throws std::runtime_error naming the file and what it does not support.
RgbImage read_png(const std::filesystem::path& path);

}  // namespace fibertune::testing
