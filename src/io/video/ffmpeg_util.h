// Internal helpers shared by the decoder and the writer: owning pointers for FFmpeg's objects,
// one-line error text for FFmpeg's error codes, and the process-wide logging setup.
// Private to src/io/video: the public headers never include FFmpeg.
#pragma once

#include <memory>
#include <string>

extern "C" {
#include <libavcodec/avcodec.h>
#include <libavformat/avformat.h>
#include <libavutil/frame.h>
#include <libswscale/swscale.h>
}

namespace fibertune::video {

// Silences FFmpeg's own printing to stderr below error level, keeps the last error line of
// each thread for error_text(), and (once per process) asks SVT-AV1, which logs through
// its own channel, for errors only. Safe to call from every constructor.
void init_ffmpeg();

// av_strerror's text for `code`, followed by the last error FFmpeg logged on this thread since
// the previous call, if any (it often says more than the code: "moov atom not found").
std::string error_text(int code);

// Forgets the error line FFmpeg logged before an operation, so error_text() after it cannot
// report a stale message from an earlier, unrelated call.
void discard_ffmpeg_log();

struct FormatInputDeleter {
  void operator()(AVFormatContext* context) const { avformat_close_input(&context); }
};
// A muxer and, if still open, its output file. The writer closes the file itself on success
// (to see the error of the last write); this covers every path that gives up.
struct FormatOutputDeleter {
  void operator()(AVFormatContext* context) const {
    if (context->pb != nullptr && !(context->oformat->flags & AVFMT_NOFILE)) avio_closep(&context->pb);
    avformat_free_context(context);
  }
};
struct CodecContextDeleter {
  void operator()(AVCodecContext* context) const { avcodec_free_context(&context); }
};
struct FrameDeleter {
  void operator()(AVFrame* frame) const { av_frame_free(&frame); }
};
struct PacketDeleter {
  void operator()(AVPacket* packet) const { av_packet_free(&packet); }
};
struct SwsContextDeleter {
  void operator()(SwsContext* context) const { sws_freeContext(context); }
};

using InputFormatPtr = std::unique_ptr<AVFormatContext, FormatInputDeleter>;
using OutputFormatPtr = std::unique_ptr<AVFormatContext, FormatOutputDeleter>;
using CodecContextPtr = std::unique_ptr<AVCodecContext, CodecContextDeleter>;
using FramePtr = std::unique_ptr<AVFrame, FrameDeleter>;
using PacketPtr = std::unique_ptr<AVPacket, PacketDeleter>;
using SwsContextPtr = std::unique_ptr<SwsContext, SwsContextDeleter>;

// av_frame_alloc / av_packet_alloc that throw std::bad_alloc instead of returning null.
FramePtr make_frame();
PacketPtr make_packet();

}  // namespace fibertune::video
