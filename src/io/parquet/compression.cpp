#include "io/parquet/compression.h"

#include <algorithm>
#include <memory>

#include "core/error.h"

#ifdef FIBERTUNE_HAVE_SNAPPY
#include <snappy-c.h>
#endif
#ifdef FIBERTUNE_HAVE_ZSTD
#include <zstd.h>
#endif
#include <zlib.h>

namespace fibertune::parquet {
namespace {

[[noreturn]] void unavailable(Codec codec) {
  const char* library = codec == Codec::kSnappy ? "libsnappy (Debian: libsnappy-dev)"
                        : codec == Codec::kZstd ? "libzstd (Debian: libzstd-dev)"
                                                : nullptr;
  if (library != nullptr) fail("codec ", to_string(codec), " is unavailable: fibertune was built without ", library);
  fail("codec ", to_string(codec), " is not supported");
}

// Where a streaming decompressor writes: a buffer that grows with what the stream actually
// produces, so that a page header's declared size (untrusted) is never allocated up front. It
// stops one byte past the declared size, which is how "more than declared" shows.
class StreamOutput {
 public:
  StreamOutput(const char* codec, size_t declared, size_t compressed) : codec_(codec), declared_(declared) {
    // Pages compress a few times at best; start there and double from it.
    out_.resize(std::min(cap(), std::max<size_t>(size_t{64} << 10, 4 * compressed)));
  }

  // Space after the `produced` bytes written so far.
  std::span<uint8_t> room(size_t produced) {
    check(produced <= declared_, codec_, " data expands to more than ", declared_, " bytes");
    if (produced == out_.size()) out_.resize(std::min(cap(), 2 * out_.size()));
    return {reinterpret_cast<uint8_t*>(out_.data()) + produced, out_.size() - produced};
  }

  // The output once the stream has ended, which must be exactly the declared size.
  std::string finish(size_t produced) {
    check(produced <= declared_, codec_, " data expands to more than ", declared_, " bytes");
    check(produced == declared_, codec_, " data expands to ", produced, " bytes, not ", declared_);
    out_.resize(produced);
    return std::move(out_);
  }

 private:
  size_t cap() const { return declared_ + 1; }

  const char* codec_;
  size_t declared_;
  std::string out_;
};

// Inflates gzip (or zlib) streams, including several concatenated gzip members.
std::string gunzip(std::span<const uint8_t> data, size_t uncompressed_size) {
  z_stream stream{};
  // ref: zlib inflateInit2, windowBits 15 + 32 detects the gzip or zlib header.
  check(inflateInit2(&stream, 15 + 32) == Z_OK, "GZIP: inflateInit2 failed");
  const std::unique_ptr<z_stream, int (*)(z_stream*)> end(&stream, inflateEnd);
  stream.next_in = const_cast<Bytef*>(data.data());
  stream.avail_in = static_cast<uInt>(data.size());
  StreamOutput out("GZIP", uncompressed_size, data.size());
  size_t produced = 0;
  int status = Z_OK;
  while (status != Z_STREAM_END || stream.avail_in > 0) {
    if (status == Z_STREAM_END) inflateReset(&stream);  // another gzip member follows
    const std::span<uint8_t> room = out.room(produced);
    stream.next_out = room.data();
    stream.avail_out = static_cast<uInt>(room.size());
    status = inflate(&stream, Z_NO_FLUSH);
    produced += room.size() - stream.avail_out;
    // Z_BUF_ERROR here means no progress: the input ended before the stream did.
    check(status == Z_OK || status == Z_STREAM_END, "GZIP data is corrupt or truncated");
  }
  return out.finish(produced);
}

#ifdef FIBERTUNE_HAVE_ZSTD
// Decompresses one or more concatenated ZSTD frames.
std::string unzstd(std::span<const uint8_t> data, size_t uncompressed_size) {
  const std::unique_ptr<ZSTD_DStream, size_t (*)(ZSTD_DStream*)> stream(ZSTD_createDStream(), ZSTD_freeDStream);
  check(stream != nullptr && !ZSTD_isError(ZSTD_initDStream(stream.get())), "ZSTD: ZSTD_initDStream failed");
  ZSTD_inBuffer in{data.data(), data.size(), 0};
  StreamOutput out("ZSTD", uncompressed_size, data.size());
  size_t produced = 0;
  size_t hint = 1;  // ref: ZSTD_decompressStream returns 0 once a frame is decoded and flushed
  while (hint != 0 || in.pos < in.size) {
    const std::span<uint8_t> room = out.room(produced);
    ZSTD_outBuffer buffer{room.data(), room.size(), 0};
    hint = ZSTD_decompressStream(stream.get(), &buffer, &in);
    check(!ZSTD_isError(hint), "ZSTD data is corrupt: ", ZSTD_isError(hint) ? ZSTD_getErrorName(hint) : "");
    produced += buffer.pos;
    // Room left and all input taken, yet the frame is unfinished: the data was cut short.
    check(hint == 0 || in.pos < in.size || buffer.pos == buffer.size, "ZSTD data is truncated");
  }
  return out.finish(produced);
}
#endif

#ifdef FIBERTUNE_HAVE_SNAPPY
// Snappy has no streaming decoder in its C API, but its longest element, a copy with a 2-byte
// offset, writes at most 64 bytes for 3 of input: a length header beyond that is a lie, refused
// before the buffer is allocated. ref: snappy format_description.txt, "Copy with 2-byte offset"
std::string unsnappy(std::span<const uint8_t> data, size_t uncompressed_size) {
  const char* in = reinterpret_cast<const char*>(data.data());
  size_t length = 0;
  check(snappy_uncompressed_length(in, data.size(), &length) == SNAPPY_OK, "SNAPPY data has a corrupt length header");
  check(length == uncompressed_size, "SNAPPY data expands to ", length, " bytes, not ", uncompressed_size);
  check(length <= (data.size() / 3 + 1) * 64, "SNAPPY data of ", data.size(), " bytes cannot expand to the ", length,
        " bytes its header declares");
  std::string out(length, '\0');
  check(snappy_uncompress(in, data.size(), out.data(), &length) == SNAPPY_OK && length == out.size(),
        "SNAPPY data is corrupt");
  return out;
}
#endif

}  // namespace

bool codec_available(Codec codec) {
  switch (codec) {
    case Codec::kUncompressed: return true;
#ifdef FIBERTUNE_HAVE_SNAPPY
    case Codec::kSnappy: return true;
#endif
#ifdef FIBERTUNE_HAVE_ZSTD
    case Codec::kZstd: return true;
#endif
    case Codec::kGzip: return true;
    default: return false;
  }
}

Codec default_codec() { return codec_available(Codec::kSnappy) ? Codec::kSnappy : Codec::kUncompressed; }

std::string decompress(Codec codec, std::span<const uint8_t> data, size_t uncompressed_size) {
  switch (codec) {
    case Codec::kUncompressed:
      check(data.size() == uncompressed_size, "uncompressed page holds ", data.size(), " bytes, header says ",
            uncompressed_size);
      return {reinterpret_cast<const char*>(data.data()), data.size()};
#ifdef FIBERTUNE_HAVE_SNAPPY
    case Codec::kSnappy: return unsnappy(data, uncompressed_size);
#endif
#ifdef FIBERTUNE_HAVE_ZSTD
    case Codec::kZstd: return unzstd(data, uncompressed_size);
#endif
    case Codec::kGzip: return gunzip(data, uncompressed_size);
    default: unavailable(codec);
  }
}

std::string compress(Codec codec, std::string_view data) {
  switch (codec) {
    case Codec::kUncompressed: return std::string(data);
#ifdef FIBERTUNE_HAVE_SNAPPY
    case Codec::kSnappy: {
      size_t length = snappy_max_compressed_length(data.size());
      std::string out(length, '\0');
      check(snappy_compress(data.data(), data.size(), out.data(), &length) == SNAPPY_OK, "SNAPPY compression failed");
      out.resize(length);
      return out;
    }
#endif
#ifdef FIBERTUNE_HAVE_ZSTD
    case Codec::kZstd: {
      std::string out(ZSTD_compressBound(data.size()), '\0');
      const size_t n = ZSTD_compress(out.data(), out.size(), data.data(), data.size(), 3);
      check(!ZSTD_isError(n), "ZSTD compression failed");
      out.resize(n);
      return out;
    }
#endif
    case Codec::kGzip: {
      z_stream stream{};
      // ref: zlib deflateInit2, windowBits 15 + 16 writes a gzip header, as Parquet GZIP requires.
      check(deflateInit2(&stream, Z_DEFAULT_COMPRESSION, Z_DEFLATED, 15 + 16, 8, Z_DEFAULT_STRATEGY) == Z_OK,
            "GZIP: deflateInit2 failed");
      std::string out(deflateBound(&stream, static_cast<uLong>(data.size())), '\0');
      stream.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(data.data()));
      stream.avail_in = static_cast<uInt>(data.size());
      stream.next_out = reinterpret_cast<Bytef*>(out.data());
      stream.avail_out = static_cast<uInt>(out.size());
      const int status = deflate(&stream, Z_FINISH);
      out.resize(out.size() - stream.avail_out);
      deflateEnd(&stream);
      check(status == Z_STREAM_END, "GZIP compression failed");
      return out;
    }
    default: unavailable(codec);
  }
}

}  // namespace fibertune::parquet
