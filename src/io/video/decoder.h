// Reading frames of a video file by presentation time, the way LeRobot datasets address their
// camera streams: an MP4 (AV1 by default; H.264, HEVC and VP9 too, MKV containers as well)
// that may hold many episodes one after another, where the frame of a sample is found at
// `from_timestamp + timestamp` seconds.
//
// Errors (a missing or unreadable file, a file without a supported video stream, a decode
// error, a timestamp with no frame near it) are fibertune::Error with a one-line message
// naming the file, and the timestamp where one was asked for. In a build without FFmpeg every
// constructor throws a fibertune::Error saying video support was not built.
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <vector>

namespace fibertune::video {

// LeRobot's default tolerance between a requested timestamp and the frame returned for it.
inline constexpr double kDefaultToleranceS = 1e-4;

// One decoded picture: 8-bit RGB, rows top to bottom, pixels interleaved (HWC), no padding.
struct Frame {
  int width = 0;
  int height = 0;
  std::vector<uint8_t> rgb;  // width * height * 3 bytes
  double timestamp_s = 0;    // presentation time of the frame in the file
};

// What the file's video stream says about itself.
struct StreamInfo {
  int width = 0;
  int height = 0;
  double fps = 0;                      // average frame rate; 0 when the file does not say
  double duration_s = 0;               // of the stream, else of the file; 0 when unknown
  std::optional<int64_t> frame_count;  // when the container records it
  std::string codec;                   // FFmpeg's codec name: "av1", "h264", "hevc", "vp9"
  std::string decoder;                 // the decoder used, e.g. "libdav1d"
};

struct DecoderOptions {
  // Decoder threads (FFmpeg frame and slice threading); 0 lets FFmpeg choose from the cores.
  int threads = 0;
};

// Decodes one video file. Not thread-safe: use one Decoder per thread (they are independent).
class Decoder {
 public:
  // Opens `path`, picks its best video stream and opens a decoder for it (libdav1d for AV1
  // when FFmpeg has it). Throws fibertune::Error if the file is missing, not a media file, has
  // no video stream, or its codec is not one of AV1, H.264, HEVC, VP9.
  explicit Decoder(const std::filesystem::path& path, DecoderOptions options = {});
  ~Decoder();
  Decoder(Decoder&&) noexcept;
  Decoder& operator=(Decoder&&) noexcept;

  const StreamInfo& info() const;

  // The frame whose presentation time is nearest `timestamp_s`. Seeks to the key frame at or
  // before the timestamp and decodes forward, unless the decoder already stands before the
  // timestamp with no key frame in between, in which case it just decodes on.
  // Throws fibertune::Error when the timestamp is negative or not finite, when the nearest
  // frame is farther than `tolerance_s` (past the end, for instance; the message gives the
  // nearest available time), or on a read or decode error.
  Frame frame_at(double timestamp_s, double tolerance_s = kDefaultToleranceS);

  // As above, writing the pixels into `rgb`, which must hold info().width * height * 3
  // bytes; returns the frame's presentation time.
  double frame_at(double timestamp_s, std::span<uint8_t> rgb, double tolerance_s = kDefaultToleranceS);

  // The frames nearest each timestamp, in the order given. Any order works; sorted timestamps
  // (consecutive frames of an episode) are fastest, being decoded in one forward pass.
  std::vector<Frame> frames_at(std::span<const double> timestamps_s, double tolerance_s = kDefaultToleranceS);

  // As above into one buffer of timestamps_s.size() frames of width * height * 3 bytes each
  // (an N x H x W x 3 batch).
  void frames_at(std::span<const double> timestamps_s, std::span<uint8_t> rgb, double tolerance_s = kDefaultToleranceS);

 private:
  class Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace fibertune::video
