// Encode synthetic frames, decode them again: quality, frame identity and stream information.
#include <gtest/gtest.h>

#include <algorithm>
#include <iostream>
#include <string>
#include <vector>

#include "io/video/decoder.h"
#include "support/test_support.h"
#include "synthetic_video.h"

namespace fibertune::testing {
namespace {

// Decodes every frame in order and checks its index and its PSNR against the source.
void expect_faithful(const SharedVideo& video, const std::string& label) {
  video::Decoder decoder(video.path);
  std::vector<double> timestamps;
  for (int i = 0; i < video.frames; ++i) timestamps.push_back(static_cast<double>(i) / video.fps);
  const auto frames = decoder.frames_at(timestamps);
  ASSERT_EQ(frames.size(), static_cast<size_t>(video.frames));

  double min_psnr = 1e9;
  double sum_psnr = 0;
  for (int i = 0; i < video.frames; ++i) {
    const auto source = synthetic_frame(video.width, video.height, i);
    EXPECT_EQ(read_marker(frames[i].rgb, video.width, video.height), i);
    EXPECT_NEAR(frames[i].timestamp_s, timestamps[i], 1e-9);
    const double db = psnr(source, frames[i].rgb);
    EXPECT_GE(db, 35.0) << label << " frame " << i;
    min_psnr = std::min(min_psnr, db);
    sum_psnr += db;
  }
  std::cout << label << ": " << video.frames << " frames, PSNR min " << min_psnr << " dB, mean "
            << sum_psnr / video.frames << " dB\n";
}

TEST(VideoRoundTrip, Av1AtDefaultCrfKeepsEveryFrameAbove35dB) {
  expect_faithful(av1_video(), "AV1 (libsvtav1 CRF 30, decoded by libdav1d)");
}

TEST(VideoRoundTrip, H264KeepsEveryFrameAbove35dB) { expect_faithful(h264_video(), "H.264 (libx264 CRF 23)"); }

TEST(VideoRoundTrip, StreamInfoDescribesTheFile) {
  const auto& av1 = av1_video();
  video::Decoder decoder(av1.path);
  const auto& info = decoder.info();
  EXPECT_EQ(info.width, 96);
  EXPECT_EQ(info.height, 96);
  EXPECT_DOUBLE_EQ(info.fps, 30.0);
  EXPECT_NEAR(info.duration_s, static_cast<double>(av1.frames) / 30, 1e-6);
  ASSERT_TRUE(info.frame_count.has_value());
  EXPECT_EQ(*info.frame_count, av1.frames);
  EXPECT_EQ(info.codec, "av1");
  EXPECT_EQ(info.decoder, "libdav1d");

  video::Decoder h264(h264_video().path);
  EXPECT_EQ(h264.info().codec, "h264");
  EXPECT_EQ(h264.info().frame_count, h264_video().frames);
}

// HEVC in MP4 and VP9 in Matroska: the other codecs LeRobot datasets come in. 25 fps, because
// Matroska stores milliseconds and 1/25 s is a whole number of them.
struct OtherCodec {
  const char* encoder;
  const char* file;
  const char* codec;
};

class VideoOtherCodecs : public TempDirTest, public ::testing::WithParamInterface<OtherCodec> {};

TEST_P(VideoOtherCodecs, DecodeEveryFrame) {
  const auto& param = GetParam();
  const auto path = dir_ / param.file;
  constexpr int kFrames = 12;
  write_synthetic_video(path, 64, 64, kFrames, {.fps = 25, .encoder = param.encoder});
  video::Decoder decoder(path);
  EXPECT_EQ(decoder.info().codec, param.codec);
  double min_psnr = 1e9;
  for (int i = 0; i < kFrames; ++i) {
    const auto frame = decoder.frame_at(i / 25.0);
    EXPECT_EQ(read_marker(frame.rgb, 64, 64), i) << param.file;
    min_psnr = std::min(min_psnr, psnr(frame.rgb, synthetic_frame(64, 64, i)));
  }
  // The encoders' default quality; only a sanity bound.
  EXPECT_GE(min_psnr, 30.0) << param.file;
  std::cout << param.encoder << " (" << param.file << "): PSNR min " << min_psnr << " dB\n";
}

INSTANTIATE_TEST_SUITE_P(Codecs, VideoOtherCodecs,
                         ::testing::Values(OtherCodec{"libx265", "hevc.mp4", "hevc"},
                                           OtherCodec{"libvpx-vp9", "vp9.mkv", "vp9"}),
                         [](const auto& info) { return std::string(info.param.codec); });

// CALVIN's 200x200 and 84x84 cameras: widths swscale's SIMD converter does not divide, which
// must neither write past the caller's buffer nor lose the last pixels of a row.
class VideoOddWidths : public TempDirTest, public ::testing::WithParamInterface<int> {};

TEST_P(VideoOddWidths, DecodesIntoExactlySizedBuffers) {
  const int side = GetParam();
  const auto path = dir_ / "odd.mp4";
  video::WriterOptions options;
  options.encoder = "libx264";
  write_synthetic_video(path, side, side, 3, options);
  video::Decoder decoder(path);
  const size_t bytes = static_cast<size_t>(side) * side * 3;
  constexpr size_t kGuard = 4096;
  constexpr uint8_t kSentinel = 0xA5;
  for (int i = 0; i < 3; ++i) {
    std::vector<uint8_t> buffer(bytes + kGuard, kSentinel);
    decoder.frame_at(i / 30.0, std::span<uint8_t>(buffer.data(), bytes));
    EXPECT_TRUE(std::all_of(buffer.begin() + bytes, buffer.end(), [](uint8_t b) { return b == kSentinel; }))
        << side << "x" << side << " frame " << i << " wrote past its buffer";
    buffer.resize(bytes);
    EXPECT_GE(psnr(buffer, synthetic_frame(side, side, i)), 30.0) << side << " frame " << i;
  }
}

INSTANTIATE_TEST_SUITE_P(Sizes, VideoOddWidths, ::testing::Values(84, 200, 66, 128));

}  // namespace
}  // namespace fibertune::testing
