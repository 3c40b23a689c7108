// Writer::bytes_written(): what the LeRobot writer sizes video files by when it rolls them.
#include <gtest/gtest.h>

#include <filesystem>
#include <vector>

#include "io/video/writer.h"
#include "support/test_support.h"
#include "synthetic_video.h"

namespace fibertune::testing {
namespace {

namespace fs = std::filesystem;

class VideoWriterBytes : public TempDirTest {};

// The one file in `dir` (the writer's temporary file while it writes).
fs::path only_file(const fs::path& dir) {
  std::vector<fs::path> files;
  for (const auto& entry : fs::directory_iterator(dir)) files.push_back(entry.path());
  EXPECT_EQ(files.size(), 1u);
  return files.empty() ? fs::path() : files.front();
}

TEST_F(VideoWriterBytes, GrowsWithFramesAndEndsAtTheFileSize) {
  for (const char* name : {"x.mp4", "x.mkv"}) {
    SCOPED_TRACE(name);
    const auto path = dir_ / name;
    video::Writer writer(path, 64, 64, {.encoder = "libx264", .gop = 2, .preset = "ultrafast"});
    const int64_t header = writer.bytes_written();
    EXPECT_GT(header, 0) << "the container header is written on open";
    int64_t last = header;
    for (int i = 0; i < 40; ++i) {
      writer.write(synthetic_frame(64, 64, i));
      const int64_t now = writer.bytes_written();
      EXPECT_GE(now, last) << "frame " << i;
      // It counts what FFmpeg still buffers, so it is never behind the bytes on disk.
      EXPECT_GE(now, static_cast<int64_t>(fs::file_size(only_file(dir_)))) << "frame " << i;
      last = now;
    }
    EXPECT_GT(last, header) << "40 frames past the encoder's lookahead added nothing";
    writer.close();
    EXPECT_EQ(writer.bytes_written(), static_cast<int64_t>(fs::file_size(path)));
    EXPECT_GE(writer.bytes_written(), last);
    fs::remove(path);
  }
}

}  // namespace
}  // namespace fibertune::testing
