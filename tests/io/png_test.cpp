// io/png.h against PNGs written by FFmpeg's encoder (tests/fixtures/png/README.md): every
// filter type, grey, palette and RGBA; our encoder round-trips; malformed files are refused.
#include "io/png.h"

#include <gtest/gtest.h>
#include <zlib.h>

#include <fstream>
#include <iterator>

#include "core/limits.h"
#include "support/test_support.h"

namespace fibertune::png {
namespace {

namespace fs = std::filesystem;
using testing::expect_error;

fs::path fixture(const std::string& name) { return fs::path(FIBERTUNE_TEST_DATA_DIR) / "png" / name; }

std::vector<uint8_t> bytes_of(const fs::path& path) {
  std::ifstream f(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(f), {}};
}

std::span<const uint8_t> span_of(const std::string& s) {
  return {reinterpret_cast<const uint8_t*>(s.data()), s.size()};
}

// The 17x9 RGB test pattern of every fixture, as FFmpeg's raw rgb24 output.
TEST(Png, DecodesFfmpegsRgbWithMixedFilters) {
  const Image image = read_file(fixture("rgb24_mixed.png"));
  EXPECT_EQ(image.width, 17);
  EXPECT_EQ(image.height, 9);
  EXPECT_EQ(image.rgb, bytes_of(fixture("testsrc.rgb")));
}

TEST(Png, DropsAlphaOfRgbaWithPaethFilters) {
  EXPECT_EQ(read_file(fixture("rgba_paeth.png")).rgb, bytes_of(fixture("testsrc.rgb")));
}

TEST(Png, ExpandsGreyAndPaletteImagesToRgb) {
  const auto grey = bytes_of(fixture("testsrc.gray"));
  const Image image = read_file(fixture("gray_avg.png"));
  ASSERT_EQ(image.rgb.size(), grey.size() * 3);
  for (size_t p = 0; p < grey.size(); ++p)
    for (size_t k = 0; k < 3; ++k) ASSERT_EQ(image.rgb[p * 3 + k], grey[p]) << "pixel " << p;
  EXPECT_EQ(read_file(fixture("pal8.png")).rgb, bytes_of(fixture("pal8.rgb")));
}

TEST(Png, EncodeRoundTrips) {
  std::vector<uint8_t> rgb(5 * 3 * 3);
  for (size_t i = 0; i < rgb.size(); ++i) rgb[i] = static_cast<uint8_t>(i * 37 + 11);
  const std::string file = encode(rgb, 5, 3);
  const Image image = decode(span_of(file), "mine.png");
  EXPECT_EQ(image.width, 5);
  EXPECT_EQ(image.height, 3);
  EXPECT_EQ(image.rgb, rgb);
  expect_error([&] { encode(rgb, 4, 3); }, {"do not make a 4x3 RGB image"});
}

// A PNG whose IHDR says `depth`/`colour`/`interlace`, with correct CRCs and a valid stream.
std::string crafted(int depth, int colour, int interlace, int64_t width = 2, int64_t height = 2) {
  std::string file = encode(std::vector<uint8_t>(12, 7), 2, 2);
  const size_t ihdr = 8 + 8;  // signature, then IHDR's length and type
  for (int i = 0; i < 4; ++i) {
    file[ihdr + i] = static_cast<char>((width >> (24 - 8 * i)) & 0xff);
    file[ihdr + 4 + i] = static_cast<char>((height >> (24 - 8 * i)) & 0xff);
  }
  file[ihdr + 8] = static_cast<char>(depth);
  file[ihdr + 9] = static_cast<char>(colour);
  file[ihdr + 12] = static_cast<char>(interlace);
  const uint32_t crc = static_cast<uint32_t>(::crc32(0, reinterpret_cast<const Bytef*>(&file[12]), 17));
  for (int i = 0; i < 4; ++i) file[ihdr + 13 + i] = static_cast<char>((crc >> (24 - 8 * i)) & 0xff);
  return file;
}

TEST(Png, RefusesWhatItDoesNotReadWithOneLine) {
  expect_error([] { read_file(fixture("rgb48.png")); }, {"rgb48.png", "bit depth 16 is not supported"});
  expect_error([] { decode(span_of(crafted(8, 2, 1)), "i.png"); }, {"i.png: interlaced PNGs are not supported"});
  expect_error([] { decode(span_of(crafted(8, 5, 0)), "c.png"); }, {"c.png: unknown colour type 5"});
  expect_error([] { decode(span_of(crafted(8, 3, 0)), "p.png"); }, {"palette image without a PLTE chunk"});
  expect_error([] { decode(span_of(crafted(8, 2, 0, 3, 2)), "s.png"); }, {"s.png: image data holds"});
  expect_error([] { decode(span_of(std::string("GIF89a")), "g.png"); }, {"g.png: not a PNG file"});
  expect_error([] { read_file(fixture("missing.png")); }, {"missing.png: not a regular file"});
}

TEST(Png, RefusesCorruptOrTruncatedFiles) {
  const std::string good = encode(std::vector<uint8_t>(48, 200), 4, 4);
  std::string flipped = good;
  flipped[8 + 25 + 8 + 1] ^= 0x40;  // the second byte of IDAT's data
  expect_error([&] { decode(span_of(flipped), "f.png"); }, {"f.png: chunk IDAT", "fails its CRC"});
  for (size_t cut : {size_t{10}, size_t{30}, good.size() - 12, good.size() - 1})
    expect_error([&] { decode(span_of(good.substr(0, cut)), "t.png"); }, {"t.png: "});
}

TEST(Png, BoundsTheImageSizeBeforeAllocating) {
  ScopedLimits small;
  small->video_max_pixels = 100;
  expect_error([] { decode(span_of(crafted(8, 2, 0, 1 << 20, 1 << 20)), "big.png"); },
               {"big.png: image of 1048576x1048576 pixels is larger than allowed", "video_max_pixels"});
}

}  // namespace
}  // namespace fibertune::png
