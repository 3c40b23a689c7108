#include "io/parquet/compression.h"

#include "core/error.h"

#ifdef FIBERTUNE_HAVE_SNAPPY
#include <snappy-c.h>
#endif
#ifdef FIBERTUNE_HAVE_ZSTD
#include <zstd.h>
#endif
#ifdef FIBERTUNE_HAVE_ZLIB
#include <zlib.h>
#endif

namespace fibertune::parquet {
namespace {

[[noreturn]] void unavailable(Codec codec) {
  const char* library = codec == Codec::kSnappy ? "libsnappy (Debian: libsnappy-dev)"
                        : codec == Codec::kZstd ? "libzstd (Debian: libzstd-dev)"
                        : codec == Codec::kGzip ? "zlib (Debian: zlib1g-dev)"
                                                : nullptr;
  if (library != nullptr) fail("codec ", to_string(codec), " is unavailable: fibertune was built without ", library);
  fail("codec ", to_string(codec), " is not supported");
}

#ifdef FIBERTUNE_HAVE_ZLIB
// Inflates gzip (or zlib) streams, including several concatenated gzip members.
std::string gunzip(std::span<const uint8_t> data, size_t uncompressed_size) {
  std::string out(uncompressed_size, '\0');
  z_stream stream{};
  // ref: zlib inflateInit2, windowBits 15 + 32 detects the gzip or zlib header.
  check(inflateInit2(&stream, 15 + 32) == Z_OK, "GZIP: inflateInit2 failed");
  stream.next_in = const_cast<Bytef*>(data.data());
  stream.avail_in = static_cast<uInt>(data.size());
  stream.next_out = reinterpret_cast<Bytef*>(out.data());
  stream.avail_out = static_cast<uInt>(out.size());
  int status = Z_OK;
  while (true) {
    status = inflate(&stream, Z_FINISH);
    if (status == Z_STREAM_END && stream.avail_in > 0 && stream.avail_out > 0) {
      inflateReset(&stream);
      continue;
    }
    break;
  }
  const size_t produced = out.size() - stream.avail_out;
  const bool full = stream.avail_out == 0;
  inflateEnd(&stream);
  if (status != Z_STREAM_END) {
    if (full) fail("GZIP data expands to more than ", uncompressed_size, " bytes");
    fail("GZIP data is corrupt or truncated");
  }
  check(produced == uncompressed_size, "GZIP data expands to ", produced, " bytes, not ", uncompressed_size);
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
#ifdef FIBERTUNE_HAVE_ZLIB
    case Codec::kGzip: return true;
#endif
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
    case Codec::kSnappy: {
      const char* in = reinterpret_cast<const char*>(data.data());
      size_t length = 0;
      check(snappy_uncompressed_length(in, data.size(), &length) == SNAPPY_OK,
            "SNAPPY data has a corrupt length header");
      check(length == uncompressed_size, "SNAPPY data expands to ", length, " bytes, not ", uncompressed_size);
      std::string out(length, '\0');
      check(snappy_uncompress(in, data.size(), out.data(), &length) == SNAPPY_OK && length == out.size(),
            "SNAPPY data is corrupt");
      return out;
    }
#endif
#ifdef FIBERTUNE_HAVE_ZSTD
    case Codec::kZstd: {
      std::string out(uncompressed_size, '\0');
      const size_t n = ZSTD_decompress(out.data(), out.size(), data.data(), data.size());
      check(!ZSTD_isError(n), "ZSTD data is corrupt: ", ZSTD_isError(n) ? ZSTD_getErrorName(n) : "");
      check(n == uncompressed_size, "ZSTD data expands to ", n, " bytes, not ", uncompressed_size);
      return out;
    }
#endif
#ifdef FIBERTUNE_HAVE_ZLIB
    case Codec::kGzip: return gunzip(data, uncompressed_size);
#endif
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
#ifdef FIBERTUNE_HAVE_ZLIB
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
#endif
    default: unavailable(codec);
  }
}

}  // namespace fibertune::parquet
