// The writer: atomic appearance of the file, option and input checks.
#include "io/video/writer.h"

#include <gtest/gtest.h>

#include <iostream>
#include <stdexcept>
#include <string>

#include "core/error.h"
#include "io/video/decoder.h"
#include "support/test_support.h"
#include "synthetic_video.h"

namespace fibertune::testing {
namespace {

class VideoWriter : public TempDirTest {
 protected:
  // Whether dir_ holds nothing at all (no final file, no temporary one).
  bool dir_is_empty() const { return std::filesystem::is_empty(dir_); }

  static inline const video::WriterOptions kFast{.encoder = "libx264", .preset = "ultrafast"};
};

TEST_F(VideoWriter, ReportsTheEncoderAndFrameCount) {
  const auto path = dir_ / "x.mp4";
  video::Writer writer(path, 64, 64, kFast);
  EXPECT_EQ(writer.encoder(), "libx264");
  writer.write(synthetic_frame(64, 64, 0));
  writer.write(synthetic_frame(64, 64, 1));
  EXPECT_EQ(writer.frames_written(), 2);
  EXPECT_FALSE(std::filesystem::exists(path)) << "visible before close()";
  writer.close();
  EXPECT_EQ(video::Decoder(path).info().frame_count, 2);
}

TEST_F(VideoWriter, ExceptionMidWriteLeavesNothing) {
  const auto path = dir_ / "episode.mp4";
  try {
    video::Writer writer(path, 64, 64, kFast);
    for (int i = 0; i < 10; ++i) {
      writer.write(synthetic_frame(64, 64, i));
      if (i == 5) throw std::runtime_error("the robot disconnected");
    }
    writer.close();
  } catch (const std::runtime_error&) {}
  EXPECT_TRUE(dir_is_empty());
}

TEST_F(VideoWriter, DestroyedWithoutCloseLeavesNothingAndKeepsAnOldFile) {
  const auto path = dir_ / "episode.mp4";
  write_bytes(path, "previous content");
  {
    video::Writer writer(path, 64, 64, kFast);
    writer.write(synthetic_frame(64, 64, 0));
  }
  EXPECT_EQ(read_bytes(path), "previous content");
  std::filesystem::remove(path);
  EXPECT_TRUE(dir_is_empty());
}

TEST_F(VideoWriter, FailedWriteLeavesNothing) {
  const auto path = dir_ / "episode.mp4";
  {
    video::Writer writer(path, 64, 64, kFast);
    writer.write(synthetic_frame(64, 64, 0));
    const std::string message = error_of([&] { writer.write(synthetic_frame(32, 32, 1)); });
    EXPECT_NE(message.find(path.string()), std::string::npos) << message;
    EXPECT_NE(message.find("a 64x64 RGB frame has 12288"), std::string::npos) << message;
  }
  EXPECT_TRUE(dir_is_empty());
}

TEST_F(VideoWriter, CloseTwiceAndWriteAfterCloseFail) {
  const auto path = dir_ / "episode.mp4";
  video::Writer writer(path, 64, 64, kFast);
  writer.write(synthetic_frame(64, 64, 0));
  writer.close();
  EXPECT_NE(error_of([&] { writer.close(); }).find("close() called twice"), std::string::npos);
  EXPECT_NE(error_of([&] { writer.write(synthetic_frame(64, 64, 1)); }).find("after close()"), std::string::npos);
  EXPECT_TRUE(std::filesystem::exists(path));
}

TEST_F(VideoWriter, InvalidOptionsFailNamingTheFile) {
  const auto path = dir_ / "episode.mp4";
  auto open = [&](int width, int height, video::WriterOptions options) {
    return error_of([&] { video::Writer(path, width, height, options); });
  };
  EXPECT_NE(open(63, 64, kFast).find("positive and even"), std::string::npos);
  EXPECT_NE(open(64, 64, {.fps = 0}).find("fps must be positive"), std::string::npos);
  EXPECT_NE(open(64, 64, {.encoder = "no-such-encoder"}).find("no encoder named no-such-encoder"), std::string::npos);
  EXPECT_NE(open(64, 64, {.encoder = "mpeg4", .preset = "fast"}).find("has no option preset"), std::string::npos);
  EXPECT_NE(open(64, 64, {.encoder = "libx264", .preset = "warp-speed"}).find(path.string()), std::string::npos);
  EXPECT_NE(error_of([&] {
              video::Writer(dir_ / "episode.unknown-extension", 64, 64, kFast);
            }).find("cannot choose a container"),
            std::string::npos);
  EXPECT_NE(error_of([&] {
              video::Writer(dir_ / "no" / "such" / "dir.mp4", 64, 64, kFast);
            }).find("cannot create the temporary file"),
            std::string::npos);
  EXPECT_TRUE(dir_is_empty());
}

TEST_F(VideoWriter, CrfAndPresetReachTheEncoder) {
  auto psnr_at_crf = [&](int crf) {
    const auto path = dir_ / ("crf" + std::to_string(crf) + ".mp4");
    write_synthetic_video(path, 64, 64, 4, {.crf = crf, .preset = "12"});
    return psnr(video::Decoder(path).frame_at(1 / 30.0).rgb, synthetic_frame(64, 64, 1));
  };
  const double fine = psnr_at_crf(10);
  const double coarse = psnr_at_crf(60);
  std::cout << "AV1 frame 1 at CRF 10: " << fine << " dB, at CRF 60: " << coarse << " dB\n";
  EXPECT_GT(fine, coarse + 3);
  const std::string message = error_of([&] { video::Writer(dir_ / "x.mp4", 64, 64, {.preset = "99"}); });
  EXPECT_NE(message.find("cannot open the libsvtav1 encoder"), std::string::npos) << message;
}

TEST_F(VideoWriter, PresentationTimesAreExactMultiplesOfTheFramePeriod) {
  // 15 fps over 3 s: any drift in the time stamps would push late frames past the tolerance.
  const auto path = dir_ / "slow.mp4";
  write_synthetic_video(path, 64, 64, 45, {.fps = 15, .encoder = "libx264", .preset = "ultrafast"});
  video::Decoder decoder(path);
  EXPECT_DOUBLE_EQ(decoder.info().fps, 15.0);
  for (const int i : {0, 1, 22, 44}) {
    const auto frame = decoder.frame_at(i / 15.0, 1e-9);
    EXPECT_EQ(read_marker(frame.rgb, 64, 64), i);
  }
}

}  // namespace
}  // namespace fibertune::testing
