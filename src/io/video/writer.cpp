#include "io/video/writer.h"

#include <pthread.h>
#include <sched.h>

#include <algorithm>
#include <new>
#include <string_view>
#include <system_error>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/log.h"
#include "io/video/ffmpeg_util.h"

extern "C" {
#include <libavutil/dict.h>
}

namespace fibertune::video {
namespace {

constexpr std::string_view kSvtAv1 = "libsvtav1";
constexpr std::string_view kX264 = "libx264";
constexpr std::string_view kX265 = "libx265";
constexpr int kSvtAv1Crf = 30;  // LeRobot's default
constexpr int kX264Crf = 23;    // x264's own default, the usual "visually transparent" point

// SVT-AV1 raises the calling thread to SCHED_FIFO priority 99 when the process runs as root,
// and threads created from it later inherit that: a training loop started in the same process
// (`fibertune demo` records, then trains) then runs its loader and compute threads as
// real-time threads that starve one another. Each call into the encoder restores the caller's
// own policy afterwards.
class KeepThreadScheduling {
 public:
  KeepThreadScheduling() { saved_ = pthread_getschedparam(pthread_self(), &policy_, &param_) == 0; }
  ~KeepThreadScheduling() {
    int policy = 0;
    sched_param param{};
    if (saved_ && pthread_getschedparam(pthread_self(), &policy, &param) == 0 &&
        (policy != policy_ || param.sched_priority != param_.sched_priority))
      pthread_setschedparam(pthread_self(), policy_, &param_);
  }
  KeepThreadScheduling(const KeepThreadScheduling&) = delete;
  KeepThreadScheduling& operator=(const KeepThreadScheduling&) = delete;

 private:
  bool saved_ = false;
  int policy_ = 0;
  sched_param param_{};
};

std::optional<int> default_crf(std::string_view encoder) {
  if (encoder == kSvtAv1) return kSvtAv1Crf;
  if (encoder == kX264) return kX264Crf;
  return std::nullopt;
}

}  // namespace

class Writer::Impl {
 public:
  Impl(const std::filesystem::path& path, int width, int height, WriterOptions options);

  void write(std::span<const uint8_t> rgb);
  void close();
  const std::string& encoder() const { return encoder_name_; }
  int64_t frames_written() const { return frames_; }
  int64_t bytes_written() const;

 private:
  void open_encoder(const AVCodec* encoder, const WriterOptions& options);
  void encode(const AVFrame* frame);

  // Once a write or close fails the encoder and muxer may be anywhere: the writer refuses
  // further calls and its destructor discards the temporary file.
  enum class State { kOpen, kFailed, kClosed };

  std::string name_;  // the final path, for messages
  int width_;
  int height_;
  std::string encoder_name_;
  AtomicFile temporary_;  // declared before format_: the file is closed before removal
  OutputFormatPtr format_;
  CodecContextPtr codec_;
  AVStream* stream_ = nullptr;
  FramePtr frame_ = make_frame();
  PacketPtr packet_ = make_packet();
  SwsContextPtr sws_;
  int64_t frames_ = 0;
  // The furthest write position seen: a muxer may seek back to patch a size field, so the
  // current position alone can understate what the file holds.
  int64_t bytes_ = 0;
  State state_ = State::kOpen;
};

Writer::Impl::Impl(const std::filesystem::path& path, int width, int height, WriterOptions options)
    : name_(path.string()), width_(width), height_(height), temporary_(path) {
  init_ffmpeg();
  discard_ffmpeg_log();
  check(width > 0 && height > 0 && width % 2 == 0 && height % 2 == 0, name_,
        ": frame size must be positive and even for yuv420p, got ", width, "x", height);
  check(options.fps > 0, name_, ": fps must be positive, got ", options.fps);
  check(options.gop > 0, name_, ": gop must be positive, got ", options.gop);
  check(options.threads >= 0, name_, ": encoder threads must be >= 0, got ", options.threads);

  const AVCodec* encoder = avcodec_find_encoder_by_name(options.encoder.c_str());
  if (encoder == nullptr && options.encoder == kSvtAv1) {
    encoder = avcodec_find_encoder_by_name(kX264.data());
    if (encoder != nullptr) {
      log_warn(name_, ": this FFmpeg has no libsvtav1 encoder; writing H.264 with libx264 (CRF ", kX264Crf,
               ") instead");
      // SVT-AV1's CRF and preset scales mean nothing to x264.
      options.crf.reset();
      options.preset.clear();
    }
  }
  check(encoder != nullptr, name_, ": this FFmpeg has no encoder named ", options.encoder);
  check(encoder->type == AVMEDIA_TYPE_VIDEO, name_, ": ", encoder->name, " is not a video encoder");
  encoder_name_ = encoder->name;
  if (!options.crf) options.crf = default_crf(encoder_name_);

  AVFormatContext* raw = nullptr;
  int rc = avformat_alloc_output_context2(&raw, nullptr, nullptr, name_.c_str());
  if (rc < 0) fail(name_, ": cannot choose a container from the file name: ", error_text(rc));
  format_.reset(raw);

  open_encoder(encoder, options);

  stream_ = avformat_new_stream(format_.get(), nullptr);
  if (stream_ == nullptr) throw std::bad_alloc();
  stream_->time_base = codec_->time_base;  // a hint: MP4 picks a multiple of it
  stream_->avg_frame_rate = codec_->framerate;
  rc = avcodec_parameters_from_context(stream_->codecpar, codec_.get());
  if (rc < 0) fail(name_, ": cannot describe the video stream: ", error_text(rc));

  rc = avio_open(&format_->pb, temporary_.path().c_str(), AVIO_FLAG_WRITE);
  if (rc < 0) fail(name_, ": cannot create the temporary file ", temporary_.path().string(), ": ", error_text(rc));
  rc = avformat_write_header(format_.get(), nullptr);
  if (rc < 0) fail(name_, ": cannot write the container header: ", error_text(rc));
  bytes_ = std::max<int64_t>(bytes_, avio_tell(format_->pb));

  sws_.reset(sws_getContext(width_, height_, AV_PIX_FMT_RGB24, width_, height_, AV_PIX_FMT_YUV420P,
                            SWS_BICUBIC | SWS_ACCURATE_RND, nullptr, nullptr, nullptr));
  if (!sws_) fail(name_, ": cannot set up the RGB to yuv420p conversion");
  // BT.601, limited range: what the stream is tagged with, so decoders convert back alike.
  const int* bt601 = sws_getCoefficients(SWS_CS_ITU601);
  sws_setColorspaceDetails(sws_.get(), bt601, 1, bt601, 0, 0, 1 << 16, 1 << 16);

  frame_->format = AV_PIX_FMT_YUV420P;
  frame_->width = width_;
  frame_->height = height_;
  rc = av_frame_get_buffer(frame_.get(), 0);
  if (rc < 0) fail(name_, ": cannot allocate a frame: ", error_text(rc));
}

void Writer::Impl::open_encoder(const AVCodec* encoder, const WriterOptions& options) {
  codec_.reset(avcodec_alloc_context3(encoder));
  if (!codec_) throw std::bad_alloc();
  codec_->width = width_;
  codec_->height = height_;
  codec_->pix_fmt = AV_PIX_FMT_YUV420P;
  // A time base of one frame makes frame i's presentation time exactly i / fps.
  codec_->time_base = AVRational{1, options.fps};
  codec_->framerate = AVRational{options.fps, 1};
  codec_->gop_size = options.gop;
  codec_->thread_count = options.threads;
  codec_->colorspace = AVCOL_SPC_SMPTE170M;
  codec_->color_range = AVCOL_RANGE_MPEG;
  if (format_->oformat->flags & AVFMT_GLOBALHEADER) codec_->flags |= AV_CODEC_FLAG_GLOBAL_HEADER;

  AVDictionary* settings = nullptr;
  if (options.crf) av_dict_set_int(&settings, "crf", *options.crf, 0);
  if (!options.preset.empty()) av_dict_set(&settings, "preset", options.preset.c_str(), 0);
  // x265 prints a screenful of settings per file at its own info level, whatever FFmpeg's.
  if (encoder_name_ == kX265) av_dict_set(&settings, "x265-params", "log-level=error", 0);
  const int rc = [&] {
    const KeepThreadScheduling keep;
    return avcodec_open2(codec_.get(), encoder, &settings);
  }();
  // avcodec_open2 leaves behind the settings the encoder does not know.
  const AVDictionaryEntry* unknown = av_dict_get(settings, "", nullptr, AV_DICT_IGNORE_SUFFIX);
  const std::string unknown_key = unknown != nullptr ? unknown->key : "";
  av_dict_free(&settings);
  if (rc < 0) fail(name_, ": cannot open the ", encoder->name, " encoder: ", error_text(rc));
  check(unknown_key.empty(), name_, ": the ", encoder->name, " encoder has no option ", unknown_key);
}

void Writer::Impl::write(std::span<const uint8_t> rgb) {
  check(state_ == State::kOpen, name_,
        state_ == State::kClosed ? ": write after close()" : ": write after an earlier error");
  const size_t expected = static_cast<size_t>(width_) * height_ * 3;
  check(rgb.size() == expected, name_, ": frame ", frames_, " has ", rgb.size(), " bytes; a ", width_, "x", height_,
        " RGB frame has ", expected);
  discard_ffmpeg_log();
  state_ = State::kFailed;
  // The encoder may still hold a reference to the previous frame's buffers.
  const int rc = av_frame_make_writable(frame_.get());
  if (rc < 0) fail(name_, ": cannot allocate a frame: ", error_text(rc));
  const uint8_t* source[4] = {rgb.data(), nullptr, nullptr, nullptr};
  const int source_stride[4] = {width_ * 3, 0, 0, 0};
  sws_scale(sws_.get(), source, source_stride, 0, height_, frame_->data, frame_->linesize);
  frame_->pts = frames_;
  encode(frame_.get());
  ++frames_;
  state_ = State::kOpen;
}

void Writer::Impl::close() {
  check(state_ == State::kOpen, name_,
        state_ == State::kClosed ? ": close() called twice" : ": close after an earlier error");
  discard_ffmpeg_log();
  state_ = State::kFailed;
  encode(nullptr);
  int rc = av_write_trailer(format_.get());
  if (rc < 0) fail(name_, ": cannot finish the container: ", error_text(rc));
  bytes_ = std::max<int64_t>(bytes_, avio_tell(format_->pb));
  rc = avio_closep(&format_->pb);
  if (rc < 0) fail(name_, ": cannot finish writing (disk full?): ", error_text(rc));
  temporary_.commit();
  // The closed file is the authority (the trailer may have been written at a seek).
  std::error_code ec;
  const auto size = std::filesystem::file_size(temporary_.target(), ec);
  if (!ec) bytes_ = static_cast<int64_t>(size);
  state_ = State::kClosed;
}

// Sends `frame` (null: the end of the stream) and writes out every packet the encoder has
// ready.
void Writer::Impl::encode(const AVFrame* frame) {
  const KeepThreadScheduling keep;
  int rc = avcodec_send_frame(codec_.get(), frame);
  if (rc < 0) fail(name_, ": the ", encoder_name_, " encoder failed at frame ", frames_, ": ", error_text(rc));
  while (true) {
    rc = avcodec_receive_packet(codec_.get(), packet_.get());
    if (rc == AVERROR(EAGAIN) || rc == AVERROR_EOF) return;
    if (rc < 0) fail(name_, ": the ", encoder_name_, " encoder failed at frame ", frames_, ": ", error_text(rc));
    // Each packet is one frame; not every encoder says so, and the muxer needs it for the
    // duration of the last frame.
    packet_->duration = 1;
    av_packet_rescale_ts(packet_.get(), codec_->time_base, stream_->time_base);
    packet_->stream_index = stream_->index;
    rc = av_interleaved_write_frame(format_.get(), packet_.get());  // leaves packet_ blank
    if (rc < 0) fail(name_, ": cannot write to ", temporary_.path().string(), ": ", error_text(rc));
    bytes_ = std::max<int64_t>(bytes_, avio_tell(format_->pb));
  }
}

int64_t Writer::Impl::bytes_written() const {
  if (state_ != State::kClosed && format_ && format_->pb) return std::max<int64_t>(bytes_, avio_tell(format_->pb));
  return bytes_;
}

Writer::Writer(const std::filesystem::path& path, int width, int height, WriterOptions options)
    : impl_(std::make_unique<Impl>(path, width, height, std::move(options))) {}
Writer::~Writer() = default;
Writer::Writer(Writer&&) noexcept = default;
Writer& Writer::operator=(Writer&&) noexcept = default;

void Writer::write(std::span<const uint8_t> rgb) { impl_->write(rgb); }
void Writer::close() { impl_->close(); }
const std::string& Writer::encoder() const { return impl_->encoder(); }
int64_t Writer::frames_written() const { return impl_->frames_written(); }
int64_t Writer::bytes_written() const { return impl_->bytes_written(); }

}  // namespace fibertune::video
