// Finding frames by timestamp: exact and tolerant matches, random order against the forward
// batch, backward seeks, LeRobot v3.0 episodes concatenated in one file, and the end.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <numeric>
#include <random>
#include <string>
#include <vector>

#include "core/error.h"
#include "io/video/decoder.h"
#include "support/test_support.h"
#include "synthetic_video.h"

namespace fibertune::testing {
namespace {

int marker_at(video::Decoder& decoder, double timestamp_s, double tolerance_s = video::kDefaultToleranceS) {
  const auto& info = decoder.info();
  return read_marker(decoder.frame_at(timestamp_s, tolerance_s).rgb, info.width, info.height);
}

TEST(VideoLookup, RandomOrderMatchesTheForwardBatch) {
  const auto& video = av1_video();
  std::vector<double> timestamps;
  for (int i = 0; i < video.frames; ++i) timestamps.push_back(static_cast<double>(i) / video.fps);

  video::Decoder forward(video.path);
  const size_t frame_bytes = static_cast<size_t>(video.width) * video.height * 3;
  std::vector<uint8_t> batch(timestamps.size() * frame_bytes);
  forward.frames_at(timestamps, batch);

  std::vector<int> order(video.frames);
  std::iota(order.begin(), order.end(), 0);
  std::shuffle(order.begin(), order.end(), std::mt19937(7));
  video::Decoder random(video.path, {.threads = 1});
  for (const int i : order) {
    const auto frame = random.frame_at(timestamps[i]);
    EXPECT_EQ(read_marker(frame.rgb, video.width, video.height), i);
    const std::span<const uint8_t> expected(batch.data() + i * frame_bytes, frame_bytes);
    EXPECT_TRUE(std::equal(frame.rgb.begin(), frame.rgb.end(), expected.begin()))
        << "frame " << i << " differs between random access and the forward batch";
  }
}

using VideoLookupOwnFile = TempDirTest;

TEST_F(VideoLookupOwnFile, RandomAccessWithBFramesAndLongGops) {
  // x264's "veryfast" uses B-frames: a key frame found by decode time can be shown after the
  // frames wanted, and a key frame every 30 frames makes most frames depend on others.
  const auto path = dir_ / "bframes.mp4";
  constexpr int kFrames = 75;
  write_synthetic_video(path, 64, 64, kFrames, {.encoder = "libx264", .gop = 30, .preset = "veryfast"});
  std::vector<int> order(kFrames);
  std::iota(order.begin(), order.end(), 0);
  std::shuffle(order.begin(), order.end(), std::mt19937(11));
  for (const int threads : {1, 0}) {
    video::Decoder decoder(path, {.threads = threads});
    for (const int i : order) EXPECT_EQ(marker_at(decoder, i / 30.0), i) << "threads " << threads;
  }
}

TEST(VideoLookup, SeeksBackwardAndForward) {
  video::Decoder decoder(av1_video().path);
  for (const int i : {90, 15, 16, 3, 118, 0, 60, 59, 61, 1}) {
    EXPECT_EQ(marker_at(decoder, i / 30.0), i);
  }
}

TEST(VideoLookup, QueriesWithinToleranceSucceed) {
  video::Decoder decoder(av1_video().path);
  EXPECT_EQ(marker_at(decoder, 10 / 30.0 + 0.9e-4), 10);
  EXPECT_EQ(marker_at(decoder, 20 / 30.0 - 0.9e-4), 20);
  // A third of a frame off: found with a loose tolerance, rejected with the default one.
  EXPECT_EQ(marker_at(decoder, 30 / 30.0 + 0.011, 0.02), 30);
  EXPECT_EQ(marker_at(decoder, 40 / 30.0 - 0.011, 0.02), 40);
}

TEST(VideoLookup, QueriesBeyondToleranceFailNamingTheNearestFrame) {
  const auto& video = av1_video();
  video::Decoder decoder(video.path);
  const std::string message = error_of([&] { decoder.frame_at(1.0 + 0.011); });
  EXPECT_NE(message.find(video.path.string()), std::string::npos) << message;
  EXPECT_NE(message.find("timestamp 1.011 s"), std::string::npos) << message;
  EXPECT_NE(message.find("nearest frame at 1 s"), std::string::npos) << message;
  EXPECT_EQ(message.find('\n'), std::string::npos) << message;
  // The decoder stays usable after the error.
  EXPECT_EQ(marker_at(decoder, 1.0), 30);
}

TEST(VideoLookup, FindsFramesOfConcatenatedEpisodes) {
  // LeRobot v3.0: episode k starts at from_timestamp = k * kEpisodeFrames / fps in the file.
  const auto& video = av1_video();
  video::Decoder decoder(video.path);
  for (int episode = kEpisodes - 1; episode >= 0; --episode) {
    const double from_timestamp = static_cast<double>(episode * kEpisodeFrames) / video.fps;
    for (const int frame : {0, 17, kEpisodeFrames - 1}) {
      const double timestamp = static_cast<double>(frame) / video.fps;
      EXPECT_EQ(marker_at(decoder, from_timestamp + timestamp), episode * kEpisodeFrames + frame)
          << "episode " << episode << " frame " << frame;
    }
  }
  // A batch from the middle episode, decoded in one forward pass.
  std::vector<double> timestamps;
  for (int frame = 5; frame < 15; ++frame)
    timestamps.push_back(static_cast<double>(kEpisodeFrames + frame) / video.fps);
  const auto frames = decoder.frames_at(timestamps);
  for (int k = 0; k < 10; ++k) EXPECT_EQ(read_marker(frames[k].rgb, video.width, video.height), kEpisodeFrames + 5 + k);
}

TEST(VideoLookup, LastFrameIsFoundAndThePastEndFails) {
  const auto& video = av1_video();
  video::Decoder decoder(video.path);
  const double last = static_cast<double>(video.frames - 1) / video.fps;
  EXPECT_EQ(marker_at(decoder, last), video.frames - 1);
  const std::string message = error_of([&] { decoder.frame_at(last + 1.0); });
  EXPECT_NE(message.find(video.path.string()), std::string::npos) << message;
  EXPECT_NE(message.find("the last frame of the video"), std::string::npos) << message;
  // From a fresh decoder too (the seek lands on the last key frame).
  video::Decoder fresh(video.path);
  EXPECT_NE(error_of([&] { fresh.frame_at(100.0); }).find("the last frame"), std::string::npos);
}

TEST(VideoLookup, NegativeAndNonFiniteTimestampsFail) {
  const auto& video = av1_video();
  video::Decoder decoder(video.path);
  const std::string negative = error_of([&] { decoder.frame_at(-0.5); });
  EXPECT_NE(negative.find(video.path.string()), std::string::npos) << negative;
  EXPECT_NE(negative.find("before the start"), std::string::npos) << negative;
  EXPECT_NE(error_of([&] { decoder.frame_at(std::nan("")); }).find("not a finite"), std::string::npos);
}

TEST(VideoLookup, BufferOfTheWrongSizeIsRejected) {
  video::Decoder decoder(av1_video().path);
  std::vector<uint8_t> small(100);
  EXPECT_NE(error_of([&] { decoder.frame_at(0.0, small); }).find("cannot hold"), std::string::npos);
  const std::vector<double> timestamps{0.0, 1 / 30.0};
  EXPECT_NE(error_of([&] { decoder.frames_at(timestamps, small); }).find("cannot hold"), std::string::npos);
}

}  // namespace
}  // namespace fibertune::testing
