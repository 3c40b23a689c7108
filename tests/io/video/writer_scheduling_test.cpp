// The writer leaves its caller's thread scheduling alone: SVT-AV1 raises the calling thread to
// SCHED_FIFO when the process runs as root, which made every thread a later training loop
// started real-time (and starved them). ref: src/io/video/writer.cpp KeepThreadScheduling.
#include <gtest/gtest.h>
#include <pthread.h>
#include <sched.h>

#include "io/video/writer.h"
#include "support/test_support.h"
#include "synthetic_video.h"

namespace fibertune::testing {
namespace {

class VideoWriterScheduling : public TempDirTest {};

TEST_F(VideoWriterScheduling, EncodingKeepsTheCallersPolicy) {
  int before_policy = -1;
  sched_param before{};
  ASSERT_EQ(pthread_getschedparam(pthread_self(), &before_policy, &before), 0);
  for (const char* encoder : {"libsvtav1", "libx264"}) {
    SCOPED_TRACE(encoder);
    video::Writer writer(dir_ / (std::string(encoder) + ".mp4"), 64, 64, {.encoder = encoder, .gop = 2});
    for (int i = 0; i < 8; ++i) writer.write(synthetic_frame(64, 64, i));
    writer.close();
    int policy = -1;
    sched_param param{};
    ASSERT_EQ(pthread_getschedparam(pthread_self(), &policy, &param), 0);
    EXPECT_EQ(policy, before_policy) << "the encoder changed the thread's scheduling policy";
    EXPECT_EQ(param.sched_priority, before.sched_priority);
  }
}

}  // namespace
}  // namespace fibertune::testing
