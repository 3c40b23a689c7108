#include "io/video/ffmpeg_util.h"

#include <cstdarg>
#include <cstdlib>
#include <mutex>
#include <new>
#include <string_view>

#include "core/log.h"

extern "C" {
#include <libavutil/error.h>
#include <libavutil/log.h>
}

namespace fibertune::video {
namespace {

// FFmpeg reports details ("moov atom not found", "Invalid OBU") through av_log rather than
// through its return codes; keeping the last line per thread lets an error name the cause.
thread_local std::string t_last_ffmpeg_error;

void log_callback(void* context, int level, const char* format, va_list args) {
  if (level > av_log_get_level()) return;
  char line[1024];
  int print_prefix = 0;  // FFmpeg's prefix holds a pointer: "[libdav1d @ 0x55d4...]"
  av_log_format_line2(context, level, format, args, line, sizeof line, &print_prefix);
  std::string text(line);
  while (!text.empty() && (text.back() == '\n' || text.back() == '\r')) text.pop_back();
  if (text.empty()) return;
  // The component that logged ("libdav1d", "mov,mp4,m4a,3gp,3g2,mj2") when it has a name.
  const AVClass* component = context != nullptr ? *static_cast<const AVClass**>(context) : nullptr;
  const char* name = component != nullptr ? component->item_name(context) : nullptr;
  if (name != nullptr && std::string_view(name) != "NULL") text = std::string(name) + ": " + text;
  log_debug("ffmpeg: ", text);
  t_last_ffmpeg_error = std::move(text);
}

}  // namespace

void init_ffmpeg() {
  static std::once_flag once;
  std::call_once(once, [] {
    av_log_set_level(AV_LOG_ERROR);
    av_log_set_callback(log_callback);
    // SVT-AV1 prints a banner of "Svt[info]" lines per encoder to stderr unless SVT_LOG says
    // otherwise (1 = errors). A value the user set is kept.
    setenv("SVT_LOG", "1", /*overwrite=*/0);
  });
}

std::string error_text(int code) {
  char buffer[AV_ERROR_MAX_STRING_SIZE] = {};
  av_strerror(code, buffer, sizeof buffer);
  std::string text(buffer);
  if (!t_last_ffmpeg_error.empty()) {
    text += " (" + t_last_ffmpeg_error + ")";
    t_last_ffmpeg_error.clear();
  }
  return text;
}

void discard_ffmpeg_log() { t_last_ffmpeg_error.clear(); }

FramePtr make_frame() {
  FramePtr frame(av_frame_alloc());
  if (!frame) throw std::bad_alloc();
  return frame;
}

PacketPtr make_packet() {
  PacketPtr packet(av_packet_alloc());
  if (!packet) throw std::bad_alloc();
  return packet;
}

}  // namespace fibertune::video
