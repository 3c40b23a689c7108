// Encoding RGB frames into a video file for the dataset writer, with LeRobot's defaults:
// AV1 through SVT-AV1, yuv420p, a key frame every 2 frames, CRF 30.
//
// The file appears atomically: frames go to a temporary file beside the target, which close()
// renames into place. An exception, or destroying the Writer without close(), removes the
// temporary file and leaves nothing under the final name (and an existing file untouched).
//
// Errors are fibertune::Error with a one-line message naming the file. In a build without
// FFmpeg the constructor throws a fibertune::Error saying video support was not built.
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <span>
#include <string>

namespace fibertune::video {

struct WriterOptions {
  // Frames per second; frame i is stamped with presentation time i / fps exactly.
  int fps = 30;
  // An FFmpeg encoder name. When libsvtav1 is asked for but missing from the FFmpeg build,
  // the writer logs a line and uses libx264 (H.264, CRF 23) instead.
  std::string encoder = "libsvtav1";
  // Constant rate factor; unset: 30 for libsvtav1, 23 for libx264, the encoder's own default
  // for any other encoder.
  std::optional<int> crf = std::nullopt;
  // Distance between key frames. LeRobot's 2 keeps random access cheap for training.
  int gop = 2;
  // Encoder speed preset; empty: the encoder's default. libsvtav1 takes "0" (slowest) to
  // "13", libx264 "ultrafast" to "placebo".
  std::string preset = {};
  // Encoder threads; 0 lets FFmpeg choose.
  int threads = 0;
};

class Writer {
 public:
  // Creates the temporary file beside `path` and opens the encoder for width x height frames
  // (both even: yuv420p halves the chroma planes). The container follows the extension of
  // `path` (.mp4, .mkv). Throws fibertune::Error on invalid options, an unknown encoder, an
  // option the encoder lacks, or a directory that cannot be written.
  Writer(const std::filesystem::path& path, int width, int height, WriterOptions options = {});
  // Without a successful close(), removes the temporary file.
  ~Writer();
  Writer(Writer&&) noexcept;
  Writer& operator=(Writer&&) noexcept;

  // Encodes the next frame: width * height * 3 bytes of RGB, HWC, rows top to bottom.
  // Throws fibertune::Error on a wrong size, an encoder or write error, or after close().
  void write(std::span<const uint8_t> rgb);

  // Flushes the encoder, finishes the container, syncs the file to disk and renames it to the
  // final path. Throws fibertune::Error on failure (the final path is then left as it was).
  void close();

  // The encoder in use (after any fallback), e.g. "libsvtav1".
  const std::string& encoder() const;
  int64_t frames_written() const;
  // The bytes the muxer has written so far: the furthest position it has reached in the
  // (temporary) file, counting what FFmpeg still buffers; after close(), the size of the
  // final file. Frames the encoder still holds back (its lookahead) are not in it yet.
  int64_t bytes_written() const;

 private:
  class Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace fibertune::video
