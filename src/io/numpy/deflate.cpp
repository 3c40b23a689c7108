#include "io/numpy/deflate.h"

#include <zlib.h>

#include <algorithm>
#include <limits>

#include "core/error.h"

namespace fibertune::numpy {

namespace {

// zlib counts input and output in 32-bit uInt; larger buffers are fed in slices of this size.
constexpr size_t kMaxSlice = size_t{1} << 30;
// ref: RFC 1951 / zlib FAQ — DEFLATE's best case is about 1032:1, so a declared size beyond
// this is a lie that would only make us allocate.
constexpr uint64_t kMaxDeflateRatio = 1032;
// A raw DEFLATE stream: negative window bits turn off the zlib header and checksum.
constexpr int kRawWindowBits = -15;

}  // namespace

uint32_t crc32(std::span<const std::byte> data, uint32_t crc) {
  // zlib's crc32 takes 32-bit lengths: feed large buffers in slices.
  size_t pos = 0;
  do {
    const size_t n = std::min(data.size() - pos, kMaxSlice);
    crc = static_cast<uint32_t>(::crc32(crc, reinterpret_cast<const Bytef*>(data.data() + pos), static_cast<uInt>(n)));
    pos += n;
  } while (pos < data.size());
  return crc;
}

std::vector<std::byte> inflate_raw(std::span<const std::byte> compressed, uint64_t size, const std::string& context) {
  check(size <= compressed.size() * kMaxDeflateRatio + 1024, context, ": declares ", size,
        " uncompressed bytes, more than DEFLATE can produce from ", compressed.size());
  std::vector<std::byte> out(static_cast<size_t>(size));
  z_stream stream{};
  check(inflateInit2(&stream, kRawWindowBits) == Z_OK, context, ": cannot initialise zlib");
  size_t in_pos = 0;
  size_t out_pos = 0;
  std::byte overflow{};  // where output beyond `size` lands, to detect it
  int status = Z_OK;
  while (status == Z_OK) {
    const size_t in_slice = std::min(compressed.size() - in_pos, kMaxSlice);
    stream.next_in = reinterpret_cast<Bytef*>(const_cast<std::byte*>(compressed.data() + in_pos));
    stream.avail_in = static_cast<uInt>(in_slice);
    const bool full = out_pos == out.size();
    const size_t out_slice = full ? 1 : std::min(out.size() - out_pos, kMaxSlice);
    stream.next_out = reinterpret_cast<Bytef*>(full ? &overflow : out.data() + out_pos);
    stream.avail_out = static_cast<uInt>(out_slice);
    status = inflate(&stream, Z_NO_FLUSH);
    const size_t produced = out_slice - stream.avail_out;
    const size_t consumed = in_slice - stream.avail_in;
    in_pos += consumed;
    if (full && produced > 0) {
      inflateEnd(&stream);
      fail(context, ": inflates to more than the declared ", size, " bytes");
    }
    out_pos += produced;
    if (status == Z_OK || status == Z_BUF_ERROR) {
      // No progress with output space available: the input ended before the stream did.
      if (produced == 0 && consumed == 0) {
        status = Z_BUF_ERROR;
        break;
      }
      status = Z_OK;
    }
  }
  const char* message = stream.msg;
  inflateEnd(&stream);
  check(status != Z_BUF_ERROR, context, ": DEFLATE stream is truncated");
  check(status == Z_STREAM_END, context, ": corrupt DEFLATE data (", message ? message : "zlib error", ")");
  check(out_pos == out.size(), context, ": inflates to ", out_pos, " bytes, declared ", size);
  return out;
}

}  // namespace fibertune::numpy
