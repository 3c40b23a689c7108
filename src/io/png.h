// PNG images: what LeRobot stores in an `image` feature (HF datasets' Image, PNG bytes in
// Parquet), decoded to 8-bit RGB; and the encoder our writer uses for such features.
// ref: PNG specification (W3C, 2nd edition), sections 5 (chunks), 7 (scanlines), 9 (filters),
// 11.2 (IHDR, PLTE).
//
// Read: bit depth 8, non-interlaced, colour types grey (0), RGB (2), palette (3), grey + alpha
// (4) and RGBA (6); alpha is dropped. What PIL writes for uint8 images. Images come from
// strangers: sizes are bounded by the video_max_pixels limit before anything is allocated,
// every chunk's CRC is checked, and every error is one line "NAME: ..." saying what is wrong or
// unsupported (16-bit, interlaced, ...).
#pragma once

#include <cstdint>
#include <filesystem>
#include <span>
#include <string>
#include <vector>

namespace fibertune::png {

struct Image {
  int64_t width = 0;
  int64_t height = 0;
  std::vector<uint8_t> rgb;  // [height, width, 3]
  const uint8_t* at(int64_t x, int64_t y) const { return &rgb[static_cast<size_t>((y * width + x) * 3)]; }
};

// Decodes the PNG file held in `bytes`; `name` stands for it in error messages.
Image decode(std::span<const uint8_t> bytes, const std::string& name);

// Reads and decodes the PNG file at `path`.
Image read_file(const std::filesystem::path& path);

// Encodes [height, width, 3] RGB as an 8-bit RGB PNG (each row filtered Sub, zlib's default
// level). Throws fibertune::Error on a size that does not match or an empty image.
std::string encode(std::span<const uint8_t> rgb, int64_t width, int64_t height);

}  // namespace fibertune::png
