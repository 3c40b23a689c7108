// Files the decoder must refuse with one line naming the file, and never crash on.
#include <gtest/gtest.h>
#include <sys/stat.h>

#include <cstring>
#include <random>
#include <string>

#include "core/error.h"
#include "core/limits.h"
#include "io/video/decoder.h"
#include "support/test_support.h"
#include "synthetic_video.h"

namespace fibertune::testing {
namespace {

class VideoBadInput : public TempDirTest {
 protected:
  // Asserts that opening `path` (and reading its frames) throws a one-line fibertune::Error
  // naming the file and containing `expected`.
  void expect_open_fails(const std::filesystem::path& path, const std::string& expected) {
    try {
      video::Decoder decoder(path);
      FAIL() << path << " opened";
    } catch (const Error& e) {
      const std::string message = e.what();
      EXPECT_NE(message.find(path.string()), std::string::npos) << message;
      EXPECT_NE(message.find(expected), std::string::npos) << message;
      EXPECT_EQ(message.find('\n'), std::string::npos) << message;
    }
  }
};

// A RIFF/WAVE file of 0.1 s of silence: a valid media file without a video stream.
std::string silent_wav() {
  constexpr uint32_t kRate = 8000;
  constexpr uint32_t kSamples = kRate / 10;
  std::string bytes;
  auto u32 = [&](uint32_t v) { bytes.append(reinterpret_cast<const char*>(&v), 4); };
  auto u16 = [&](uint16_t v) { bytes.append(reinterpret_cast<const char*>(&v), 2); };
  bytes += "RIFF";
  u32(36 + kSamples * 2);
  bytes += "WAVEfmt ";
  u32(16);
  u16(1);  // PCM
  u16(1);  // mono
  u32(kRate);
  u32(kRate * 2);
  u16(2);
  u16(16);
  bytes += "data";
  u32(kSamples * 2);
  bytes.append(kSamples * 2, '\0');
  return bytes;
}

TEST_F(VideoBadInput, MissingFile) { expect_open_fails(dir_ / "missing.mp4", "No such file or directory"); }

TEST_F(VideoBadInput, TextFileNamedMp4) {
  const auto path = dir_ / "notes.mp4";
  write_bytes(path, "this is not a video, just some text\n");
  expect_open_fails(path, "cannot open video");
}

TEST_F(VideoBadInput, EmptyFile) {
  const auto path = dir_ / "empty.mp4";
  write_bytes(path, "");
  expect_open_fails(path, "cannot open video");
}

TEST_F(VideoBadInput, OtherContainersAreRefused) {
  const auto path = dir_ / "audio.wav";
  write_bytes(path, silent_wav());
  expect_open_fails(path, "(containers read: MP4/MOV, Matroska/WebM)");
}

TEST_F(VideoBadInput, PlaylistNamedMp4DoesNotOpenWhatItLists) {
  // An HLS playlist is text FFmpeg would otherwise demux, opening each listed file or URL.
  write_synthetic_video(dir_ / "secret.mkv", 64, 64, 4, {.encoder = "libx264"});
  const auto path = dir_ / "playlist.mp4";
  write_bytes(
      path, "#EXTM3U\n#EXT-X-TARGETDURATION:1\n#EXTINF:1.0,\n" + (dir_ / "secret.mkv").string() + "\n#EXT-X-ENDLIST\n");
  expect_open_fails(path, "cannot open video");
}

TEST_F(VideoBadInput, FifoIsRefusedWithoutBlocking) {
  const auto path = dir_ / "pipe.mp4";
  ASSERT_EQ(::mkfifo(path.c_str(), 0600), 0);
  expect_open_fails(path, "not a regular file");
}

TEST_F(VideoBadInput, ColonInARelativeNameIsNotAProtocol) {
  write_synthetic_video(dir_ / "cam:front.mkv", 64, 64, 4, {.encoder = "libx264"});
  const auto cwd = std::filesystem::current_path();
  std::filesystem::current_path(dir_);
  try {
    video::Decoder decoder("cam:front.mkv");  // without "file:", FFmpeg would look for protocol "cam"
    EXPECT_EQ(read_marker(decoder.frame_at(0.0).rgb, 64, 64), 0);
  } catch (...) {
    std::filesystem::current_path(cwd);
    throw;
  }
  std::filesystem::current_path(cwd);
}

TEST_F(VideoBadInput, UnsupportedCodec) {
  const auto path = dir_ / "mpeg4.mp4";
  write_synthetic_video(path, 64, 64, 4, {.encoder = "mpeg4"});
  expect_open_fails(path, "unsupported video codec mpeg4");
}

TEST_F(VideoBadInput, FrameSizeOverTheLimitIsRefusedBeforeDecoding) {
  const auto path = dir_ / "large.mp4";
  write_synthetic_video(path, 64, 48, 2, {.encoder = "libx264"});
  ScopedLimits small;
  small->video_max_pixels = 64 * 48 - 1;
  expect_open_fails(path, "frames are 64x48, more than 3071 pixels (the video_max_pixels limit");
  small->video_max_pixels = 64 * 48;
  EXPECT_EQ(video::Decoder(path).info().width, 64);
}

TEST_F(VideoBadInput, TruncatedMp4) {
  // The MP4 index (moov) comes last, so a cut file cannot be opened at all.
  const std::string bytes = read_bytes(av1_video().path);
  const auto path = dir_ / "truncated.mp4";
  write_bytes(path, std::string_view(bytes).substr(0, bytes.size() * 2 / 3));
  expect_open_fails(path, "cannot open video");
}

TEST_F(VideoBadInput, TruncatedMkvLosesItsLastFrames) {
  // Matroska can be read up to the cut: the frames after it are reported missing.
  const auto full = dir_ / "full.mkv";
  constexpr int kFrames = 50;
  write_synthetic_video(full, 64, 64, kFrames, {.fps = 25, .encoder = "libx264"});
  const std::string bytes = read_bytes(full);
  const auto path = dir_ / "truncated.mkv";
  write_bytes(path, std::string_view(bytes).substr(0, bytes.size() / 2));

  video::Decoder decoder(path);
  EXPECT_EQ(read_marker(decoder.frame_at(0.0).rgb, 64, 64), 0);
  try {
    decoder.frame_at((kFrames - 1) / 25.0);
    FAIL() << "the last frame was found in a file cut in half";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(path.string()), std::string::npos) << e.what();
  }
}

TEST_F(VideoBadInput, CorruptPayloadThrowsOrDecodesButNeverCrashes) {
  // Noise over the middle of the file (the coded frames; the index at the end is intact).
  std::string bytes = read_bytes(av1_video().path);
  std::mt19937 random(3);
  for (size_t i = bytes.size() / 4; i < bytes.size() / 2; ++i) bytes[i] = static_cast<char>(random());
  const auto path = dir_ / "corrupt.mp4";
  write_bytes(path, bytes);

  video::Decoder decoder(path);
  int errors = 0;
  for (int i = 0; i < av1_video().frames; i += 3) {
    try {
      decoder.frame_at(i / 30.0);
    } catch (const Error& e) {
      ++errors;
      const std::string message = e.what();
      EXPECT_NE(message.find(path.string()), std::string::npos) << message;
      EXPECT_EQ(message.find('\n'), std::string::npos) << message;
    }
  }
  EXPECT_GT(errors, 0);
}

}  // namespace
}  // namespace fibertune::testing
