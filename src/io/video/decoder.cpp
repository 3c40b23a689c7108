#include "io/video/decoder.h"

#include <sys/stat.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <limits>
#include <new>
#include <utility>
#include <vector>

#include <fmt/format.h>

#include "core/error.h"
#include "core/limits.h"
#include "core/log.h"
#include "io/video/ffmpeg_util.h"

extern "C" {
#include <libavutil/pixdesc.h>
}

namespace fibertune::video {
namespace {

// Without an index of key frames (some MKV files), a frame at most this far ahead of the
// decoder is reached by decoding on: a seek could land before the current position anyway.
constexpr double kForwardDecodeWindowS = 1.0;

// Demuxer names FFmpeg may pick (its mp4 demuxer is "mov,mp4,...", its Matroska one
// "matroska,webm"): the containers LeRobot datasets store.
constexpr char kContainers[] = "mov,mp4,matroska,webm";

// Seconds with enough digits to tell apart the frames of an hours-long file.
std::string seconds_text(double time_s) { return fmt::format("{:.10g}", time_s); }

bool is_supported(AVCodecID id) {
  switch (id) {
    case AV_CODEC_ID_AV1:
    case AV_CODEC_ID_H264:
    case AV_CODEC_ID_HEVC:
    case AV_CODEC_ID_VP9: return true;
    default: return false;
  }
}

// dav1d is faster than FFmpeg's own AV1 decoder, which only decodes in hardware on many
// builds; FFmpeg's default for the codec otherwise.
const AVCodec* find_decoder(AVCodecID id) {
  if (id == AV_CODEC_ID_AV1) {
    if (const AVCodec* dav1d = avcodec_find_decoder_by_name("libdav1d")) return dav1d;
  }
  return avcodec_find_decoder(id);
}

}  // namespace

class Decoder::Impl {
 public:
  Impl(const std::filesystem::path& path, const DecoderOptions& options);

  const std::string& path() const { return path_; }
  const StreamInfo& info() const { return info_; }
  size_t frame_bytes() const { return static_cast<size_t>(info_.width) * info_.height * 3; }

  // Decodes the frame nearest `timestamp_s` into `rgb`; returns its presentation time.
  double frame_at(double timestamp_s, std::span<uint8_t> rgb, double tolerance_s);

 private:
  const AVFrame& nearest_frame(double timestamp_s, double tolerance_s);
  bool can_decode_forward_to(double timestamp_s) const;
  void seek_before(double timestamp_s);
  void seek_to(int64_t pts, double timestamp_s);
  void decode_next(double timestamp_s);
  void send_next_packet(double timestamp_s);
  void convert(const AVFrame& frame, std::span<uint8_t> rgb);

  double seconds(int64_t pts) const { return static_cast<double>(pts) * av_q2d(stream_->time_base); }
  double seconds(const AVFrame& frame) const { return seconds(frame.best_effort_timestamp); }
  int64_t pts_of(double time_s) const { return std::llround(time_s / av_q2d(stream_->time_base)); }

  std::string path_;
  InputFormatPtr format_;
  CodecContextPtr codec_;
  AVStream* stream_ = nullptr;
  StreamInfo info_;
  PacketPtr packet_ = make_packet();

  // The two frames decoded last, in presentation order, and a spare to decode into. A query
  // between them (or up to the next frames) needs no seek; held_ says how many are valid.
  FramePtr previous_ = make_frame();
  FramePtr latest_ = make_frame();
  FramePtr spare_ = make_frame();
  int held_ = 0;
  bool end_of_stream_ = false;              // the decoder has returned its last frame
  int64_t last_read_dts_ = AV_NOPTS_VALUE;  // decode time of the last packet sent
  // False before the first lookup and after an error, which may leave the decoder anywhere:
  // the next lookup then seeks.
  bool positioned_ = false;

  // RGB conversion, rebuilt only when the decoded frames' format changes.
  SwsContextPtr sws_;
  int sws_format_ = AV_PIX_FMT_NONE;
  int sws_colorspace_ = AVCOL_SPC_UNSPECIFIED;
  int sws_range_ = AVCOL_RANGE_UNSPECIFIED;
  std::vector<uint8_t> scratch_;  // padded RGB rows for widths swscale overruns
};

Decoder::Impl::Impl(const std::filesystem::path& path, const DecoderOptions& options) : path_(path.string()) {
  init_ffmpeg();
  discard_ffmpeg_log();
  check(options.threads >= 0, path_, ": decoder threads must be >= 0, got ", options.threads);

  // A dataset's video is opened as what it must be: a regular local file in a container LeRobot
  // writes. FFmpeg would otherwise pick any demuxer and protocol, and follow an HLS playlist
  // named .mp4 to other files or URLs; a FIFO would block the open.
  struct stat st {};
  check(::stat(path_.c_str(), &st) == 0, path_, ": cannot open video: ", std::strerror(errno));
  check(S_ISREG(st.st_mode), path_, ": cannot open video: not a regular file");
  AVDictionary* whitelists = nullptr;
  av_dict_set(&whitelists, "protocol_whitelist", "file", 0);
  av_dict_set(&whitelists, "format_whitelist", kContainers, 0);
  AVFormatContext* raw = nullptr;
  // "file:" so that a ':' in the name is not read as a protocol.
  int rc = avformat_open_input(&raw, ("file:" + path_).c_str(), nullptr, &whitelists);
  av_dict_free(&whitelists);
  if (rc < 0) fail(path_, ": cannot open video: ", error_text(rc), " (containers read: MP4/MOV, Matroska/WebM)");
  format_.reset(raw);
  rc = avformat_find_stream_info(format_.get(), nullptr);
  if (rc < 0) fail(path_, ": cannot read the stream information: ", error_text(rc));

  rc = av_find_best_stream(format_.get(), AVMEDIA_TYPE_VIDEO, -1, -1, nullptr, 0);
  if (rc < 0) fail(path_, ": no video stream in the file");
  stream_ = format_->streams[rc];
  const AVCodecParameters& parameters = *stream_->codecpar;
  const char* codec_name = avcodec_get_name(parameters.codec_id);
  check(is_supported(parameters.codec_id), path_, ": unsupported video codec ", codec_name,
        " (supported: av1, h264, hevc, vp9)");
  check(parameters.width > 0 && parameters.height > 0, path_, ": the video stream has no frame size");
  // The container's frame size sizes every decoded frame: bounded before the decoder opens.
  const uint64_t pixels = static_cast<uint64_t>(parameters.width) * static_cast<uint64_t>(parameters.height);
  check(pixels <= limits().video_max_pixels, path_, ": the video stream's frames are ", parameters.width, "x",
        parameters.height, ", more than ", limits().video_max_pixels, " pixels", limit_hint("video_max_pixels"));
  const AVCodec* decoder = find_decoder(parameters.codec_id);
  check(decoder != nullptr, path_, ": this FFmpeg build has no decoder for ", codec_name);

  codec_.reset(avcodec_alloc_context3(decoder));
  if (!codec_) throw std::bad_alloc();
  rc = avcodec_parameters_to_context(codec_.get(), &parameters);
  if (rc < 0) fail(path_, ": cannot configure the ", decoder->name, " decoder: ", error_text(rc));
  codec_->pkt_timebase = stream_->time_base;  // lets the decoder fill best_effort_timestamp
  codec_->thread_count = options.threads;
  codec_->thread_type = FF_THREAD_FRAME | FF_THREAD_SLICE;
  rc = avcodec_open2(codec_.get(), decoder, nullptr);
  if (rc < 0) fail(path_, ": cannot open the ", decoder->name, " decoder: ", error_text(rc));

  info_.width = parameters.width;
  info_.height = parameters.height;
  if (stream_->avg_frame_rate.num > 0 && stream_->avg_frame_rate.den > 0) info_.fps = av_q2d(stream_->avg_frame_rate);
  if (stream_->duration != AV_NOPTS_VALUE) {
    info_.duration_s = seconds(stream_->duration);
  } else if (format_->duration != AV_NOPTS_VALUE) {
    info_.duration_s = static_cast<double>(format_->duration) / AV_TIME_BASE;
  }
  if (stream_->nb_frames > 0) info_.frame_count = stream_->nb_frames;
  info_.codec = codec_name;
  info_.decoder = decoder->name;
}

double Decoder::Impl::frame_at(double timestamp_s, std::span<uint8_t> rgb, double tolerance_s) {
  check(rgb.size() == frame_bytes(), path_, ": an RGB buffer of ", rgb.size(), " bytes cannot hold a ", info_.width,
        "x", info_.height, " frame (", frame_bytes(), " bytes)");
  const AVFrame& frame = nearest_frame(timestamp_s, tolerance_s);
  convert(frame, rgb);
  return seconds(frame);
}

const AVFrame& Decoder::Impl::nearest_frame(double timestamp_s, double tolerance_s) {
  check(std::isfinite(timestamp_s), path_, ": timestamp ", seconds_text(timestamp_s),
        " is not a finite number of seconds");
  check(timestamp_s >= 0, path_, ": timestamp ", seconds_text(timestamp_s),
        " s is before the start of the video (0 s)");
  discard_ffmpeg_log();

  const bool positioned = std::exchange(positioned_, false);
  if (!positioned || !can_decode_forward_to(timestamp_s)) seek_before(timestamp_s);
  while (!end_of_stream_ && (held_ == 0 || seconds(*latest_) < timestamp_s)) decode_next(timestamp_s);
  positioned_ = true;

  // The latest frame is the first at or after the timestamp (or the last of the file), the
  // previous one the last before it: the nearest is one of the two.
  const AVFrame* nearest = nullptr;
  double distance = std::numeric_limits<double>::infinity();
  for (const AVFrame* frame : {held_ == 2 ? previous_.get() : nullptr, held_ >= 1 ? latest_.get() : nullptr}) {
    if (frame == nullptr) continue;
    const double d = std::abs(seconds(*frame) - timestamp_s);
    if (d < distance) {
      distance = d;
      nearest = frame;
    }
  }
  if (nearest == nullptr) fail(path_, ": no frame could be decoded near ", seconds_text(timestamp_s), " s");
  if (distance > tolerance_s) {
    const bool past_end = end_of_stream_ && nearest == latest_.get() && timestamp_s > seconds(*nearest);
    fail(path_, ": no frame within ", seconds_text(tolerance_s), " s of timestamp ", seconds_text(timestamp_s),
         " s; nearest frame at ", seconds_text(seconds(*nearest)), " s",
         past_end ? " (the last frame of the video)" : "");
  }
  return *nearest;
}

bool Decoder::Impl::can_decode_forward_to(double timestamp_s) const {
  if (held_ == 0) return false;
  const AVFrame& earliest = held_ == 2 ? *previous_ : *latest_;
  if (timestamp_s < seconds(earliest)) return false;
  if (end_of_stream_) return true;
  // Decoding on is right unless the key frame at or before the timestamp lies beyond the next
  // packet to read: only then does a seek skip packets. The index holds decode times.
  const AVIndexEntry* key = avformat_index_get_entry_from_timestamp(stream_, pts_of(timestamp_s), AVSEEK_FLAG_BACKWARD);
  if (key == nullptr || last_read_dts_ == AV_NOPTS_VALUE)
    return timestamp_s - seconds(*latest_) <= kForwardDecodeWindowS;
  const AVIndexEntry* next = avformat_index_get_entry_from_timestamp(stream_, last_read_dts_ + 1, AVSEEK_FLAG_ANY);
  return next == nullptr || key->timestamp <= next->timestamp;
}

void Decoder::Impl::seek_before(double timestamp_s) {
  const int64_t start = stream_->start_time != AV_NOPTS_VALUE ? stream_->start_time : 0;
  int64_t target = pts_of(timestamp_s);
  int64_t step = pts_of(1.0);
  while (true) {
    seek_to(target, timestamp_s);
    decode_next(timestamp_s);
    if ((held_ > 0 && seconds(*latest_) <= timestamp_s) || target <= start) return;
    // Key frames are found by decode time; with B-frames the one found can be shown after
    // the timestamp, so the frames just before it need an earlier key frame.
    target = std::max(start, target - step);
    step *= 2;
  }
}

void Decoder::Impl::seek_to(int64_t pts, double timestamp_s) {
  log_debug(path_, ": seeking to the key frame before ", seconds_text(seconds(pts)), " s for ",
            seconds_text(timestamp_s), " s");
  const int rc = av_seek_frame(format_.get(), stream_->index, pts, AVSEEK_FLAG_BACKWARD);
  if (rc < 0) fail(path_, ": cannot seek to ", seconds_text(timestamp_s), " s: ", error_text(rc));
  avcodec_flush_buffers(codec_.get());
  av_frame_unref(previous_.get());
  av_frame_unref(latest_.get());
  held_ = 0;
  end_of_stream_ = false;
  last_read_dts_ = AV_NOPTS_VALUE;
}

// Decodes one more frame into latest_ (moving the old latest_ to previous_), or sets
// end_of_stream_ when the decoder has no more.
void Decoder::Impl::decode_next(double timestamp_s) {
  while (true) {
    const int rc = avcodec_receive_frame(codec_.get(), spare_.get());
    if (rc == AVERROR_EOF) {
      end_of_stream_ = true;
      return;
    }
    if (rc == AVERROR(EAGAIN)) {
      send_next_packet(timestamp_s);
      continue;
    }
    if (rc < 0) fail(path_, ": cannot decode the video near ", seconds_text(timestamp_s), " s: ", error_text(rc));
    if (spare_->best_effort_timestamp == AV_NOPTS_VALUE) {
      av_frame_unref(spare_.get());
      fail(path_, ": a frame near ", seconds_text(timestamp_s), " s has no presentation time");
    }
    av_frame_unref(previous_.get());
    std::swap(previous_, latest_);
    std::swap(latest_, spare_);
    held_ = std::min(held_ + 1, 2);
    return;
  }
}

// Feeds the decoder the next packet of the video stream, or the end-of-stream signal.
void Decoder::Impl::send_next_packet(double timestamp_s) {
  while (true) {
    int rc = av_read_frame(format_.get(), packet_.get());
    if (rc == AVERROR_EOF) {
      rc = avcodec_send_packet(codec_.get(), nullptr);
      if (rc < 0) fail(path_, ": cannot finish decoding: ", error_text(rc));
      return;
    }
    if (rc < 0) fail(path_, ": cannot read the video near ", seconds_text(timestamp_s), " s: ", error_text(rc));
    if (packet_->stream_index != stream_->index) {
      av_packet_unref(packet_.get());
      continue;
    }
    if (packet_->dts != AV_NOPTS_VALUE) last_read_dts_ = packet_->dts;
    rc = avcodec_send_packet(codec_.get(), packet_.get());
    av_packet_unref(packet_.get());
    if (rc < 0) fail(path_, ": cannot decode the video near ", seconds_text(timestamp_s), " s: ", error_text(rc));
    return;
  }
}

void Decoder::Impl::convert(const AVFrame& frame, std::span<uint8_t> rgb) {
  check(frame.width == info_.width && frame.height == info_.height, path_, ": the frame at ",
        seconds_text(seconds(frame)), " s is ", frame.width, "x", frame.height, " but the stream is ", info_.width, "x",
        info_.height);
  if (!sws_ || frame.format != sws_format_ || frame.colorspace != sws_colorspace_ || frame.color_range != sws_range_) {
    // FFmpeg's plain conversion takes the SIMD yuv2rgb path (what PyAV uses). Horizontal
    // chroma interpolation with accurate rounding keeps ~1 dB more on colour gradients (43.4
    // against 42.5 dB for a yuv420p round trip of the test content) at several times the cost.
    sws_.reset(sws_getContext(frame.width, frame.height, static_cast<AVPixelFormat>(frame.format), frame.width,
                              frame.height, AV_PIX_FMT_RGB24, SWS_BILINEAR, nullptr, nullptr, nullptr));
    check(sws_ != nullptr, path_, ": cannot convert ", av_get_pix_fmt_name(static_cast<AVPixelFormat>(frame.format)),
          " frames to RGB");
    // The stream's colour matrix and range (BT.601 limited when the file does not say).
    const int* coefficients = sws_getCoefficients(frame.colorspace);
    sws_setColorspaceDetails(sws_.get(), coefficients, frame.color_range == AVCOL_RANGE_JPEG, coefficients, 1, 0,
                             1 << 16, 1 << 16);
    sws_format_ = frame.format;
    sws_colorspace_ = frame.colorspace;
    sws_range_ = frame.color_range;
  }
  const int row_bytes = info_.width * 3;
  if (info_.width % 16 == 0) {
    uint8_t* destination[4] = {rgb.data(), nullptr, nullptr, nullptr};
    const int destination_stride[4] = {row_bytes, 0, 0, 0};
    sws_scale(sws_.get(), frame.data, frame.linesize, 0, frame.height, destination, destination_stride);
    return;
  }
  // swscale's SIMD yuv2rgb writes whole groups of 8-16 pixels, so on a width that is not a
  // multiple of 16 it runs past the end of each row: past the caller's buffer on the last
  // one. Convert into padded scratch rows and copy the pixels out.
  const int stride = (row_bytes + 64 + 63) / 64 * 64;
  scratch_.resize(static_cast<size_t>(stride) * (info_.height + 1));
  uint8_t* destination[4] = {scratch_.data(), nullptr, nullptr, nullptr};
  const int destination_stride[4] = {stride, 0, 0, 0};
  sws_scale(sws_.get(), frame.data, frame.linesize, 0, frame.height, destination, destination_stride);
  for (int y = 0; y < info_.height; ++y)
    std::memcpy(rgb.data() + static_cast<size_t>(y) * row_bytes, scratch_.data() + static_cast<size_t>(y) * stride,
                row_bytes);
}

Decoder::Decoder(const std::filesystem::path& path, DecoderOptions options)
    : impl_(std::make_unique<Impl>(path, options)) {}
Decoder::~Decoder() = default;
Decoder::Decoder(Decoder&&) noexcept = default;
Decoder& Decoder::operator=(Decoder&&) noexcept = default;

const StreamInfo& Decoder::info() const { return impl_->info(); }

Frame Decoder::frame_at(double timestamp_s, double tolerance_s) {
  Frame frame;
  frame.width = impl_->info().width;
  frame.height = impl_->info().height;
  frame.rgb.resize(impl_->frame_bytes());
  frame.timestamp_s = impl_->frame_at(timestamp_s, frame.rgb, tolerance_s);
  return frame;
}

double Decoder::frame_at(double timestamp_s, std::span<uint8_t> rgb, double tolerance_s) {
  return impl_->frame_at(timestamp_s, rgb, tolerance_s);
}

std::vector<Frame> Decoder::frames_at(std::span<const double> timestamps_s, double tolerance_s) {
  std::vector<Frame> frames;
  frames.reserve(timestamps_s.size());
  for (const double timestamp_s : timestamps_s) frames.push_back(frame_at(timestamp_s, tolerance_s));
  return frames;
}

void Decoder::frames_at(std::span<const double> timestamps_s, std::span<uint8_t> rgb, double tolerance_s) {
  const size_t bytes = impl_->frame_bytes();
  check(rgb.size() == timestamps_s.size() * bytes, impl_->path(), ": an RGB buffer of ", rgb.size(),
        " bytes cannot hold ", timestamps_s.size(), " frames of ", bytes, " bytes");
  for (size_t i = 0; i < timestamps_s.size(); ++i)
    impl_->frame_at(timestamps_s[i], rgb.subspan(i * bytes, bytes), tolerance_s);
}

}  // namespace fibertune::video
