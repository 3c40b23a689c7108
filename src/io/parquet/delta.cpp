#include "io/parquet/delta.h"

#include <algorithm>

#include "core/error.h"
#include "io/parquet/budget.h"

namespace fibertune::parquet {
namespace {

class ByteCursor {
 public:
  explicit ByteCursor(std::span<const uint8_t> bytes) : bytes_(bytes) {}

  uint64_t varint() {
    uint64_t value = 0;
    for (int shift = 0; shift < 64; shift += 7) {
      const uint8_t b = byte();
      value |= static_cast<uint64_t>(b & 0x7f) << shift;
      if ((b & 0x80) == 0) return value;
    }
    fail("DELTA_BINARY_PACKED varint longer than 10 bytes");
  }
  int64_t zigzag() {
    const uint64_t v = varint();
    return static_cast<int64_t>(v >> 1) ^ -static_cast<int64_t>(v & 1);
  }
  uint8_t byte() {
    check(pos_ < bytes_.size(), "DELTA_BINARY_PACKED data is truncated");
    return bytes_[pos_++];
  }
  size_t left() const { return bytes_.size() - pos_; }
  size_t position() const { return pos_; }
  const uint8_t* here() const { return bytes_.data() + pos_; }
  void advance(size_t n) { pos_ += n; }

 private:
  std::span<const uint8_t> bytes_;
  size_t pos_ = 0;
};

}  // namespace

size_t decode_delta_binary_packed(std::span<const uint8_t> bytes, size_t count, std::vector<int64_t>& out) {
  ByteCursor in(bytes);
  // ref: <block size in values> <number of miniblocks in a block> <total value count> <first value>
  const uint64_t block_size = in.varint();
  const uint64_t miniblocks = in.varint();
  const uint64_t total = in.varint();
  uint64_t value = static_cast<uint64_t>(in.zigzag());
  check(block_size > 0 && block_size % 128 == 0 && block_size <= (1u << 20), "DELTA_BINARY_PACKED block size ",
        block_size, " is not a positive multiple of 128");
  check(miniblocks > 0 && block_size % miniblocks == 0 && (block_size / miniblocks) % 32 == 0,
        "DELTA_BINARY_PACKED has ", miniblocks, " miniblocks per block of ", block_size);
  check(total >= count, "DELTA_BINARY_PACKED holds ", total, " values, fewer than the ", count, " expected");
  if (count == 0) return in.position();
  const uint64_t per_miniblock = block_size / miniblocks;
  out.reserve(out.size() + count);
  out.push_back(static_cast<int64_t>(value));
  size_t left = count - 1;
  std::vector<uint8_t> widths(miniblocks);
  while (left > 0) {
    // ref: <min delta> <list of bitwidths of miniblocks> <miniblocks>
    const uint64_t min_delta = static_cast<uint64_t>(in.zigzag());
    for (auto& w : widths) {
      w = in.byte();
      check(w <= 64, "DELTA_BINARY_PACKED miniblock bit width ", int{w}, " is above 64");
    }
    for (uint64_t m = 0; m < miniblocks && left > 0; ++m) {
      const int width = widths[m];
      const size_t take = static_cast<size_t>(std::min<uint64_t>(per_miniblock, left));
      const size_t needed = (take * static_cast<size_t>(width) + 7) / 8;
      check(needed <= in.left(), "DELTA_BINARY_PACKED miniblock runs past the end of the data");
      const uint8_t* data = in.here();
      for (size_t i = 0; i < take; ++i) {
        uint64_t bit = i * static_cast<uint64_t>(width);
        uint64_t packed = 0;
        for (int b = 0; b < width; ++b, ++bit) packed |= static_cast<uint64_t>((data[bit >> 3] >> (bit & 7)) & 1) << b;
        value += min_delta + packed;  // wraps modulo 2^64, as the format specifies
        out.push_back(static_cast<int64_t>(value));
      }
      // A miniblock is always stored whole, except that the last one may be cut short.
      in.advance(std::min<size_t>(per_miniblock * static_cast<size_t>(width) / 8, in.left()));
      left -= take;
    }
  }
  return in.position();
}

namespace {

std::vector<int64_t> lengths(std::span<const uint8_t> bytes, size_t count, size_t& used, const char* what,
                             Budget& budget) {
  budget.take(count, sizeof(int64_t), "decoding DELTA byte array lengths");
  std::vector<int64_t> values;
  used = decode_delta_binary_packed(bytes, count, values);
  for (const int64_t v : values) check(v >= 0 && v <= (int64_t{1} << 31), what, " length ", v, " is out of range");
  return values;
}

}  // namespace

void decode_delta_length_byte_array(std::span<const uint8_t> bytes, size_t count, std::vector<std::string>& out,
                                    Budget& budget) {
  size_t pos = 0;
  const std::vector<int64_t> sizes = lengths(bytes, count, pos, "DELTA_LENGTH_BYTE_ARRAY", budget);
  // The values' text is at most the bytes after the lengths.
  budget.take(count * sizeof(std::string) + (bytes.size() - pos), "decoding DELTA_LENGTH_BYTE_ARRAY values");
  for (const int64_t size : sizes) {
    const auto n = static_cast<size_t>(size);
    check(n <= bytes.size() - pos, "DELTA_LENGTH_BYTE_ARRAY value of ", n, " bytes runs past the end of the page");
    out.emplace_back(reinterpret_cast<const char*>(bytes.data() + pos), n);
    pos += n;
  }
}

void decode_delta_byte_array(std::span<const uint8_t> bytes, size_t count, std::vector<std::string>& out,
                             Budget& budget) {
  size_t used = 0;
  const std::vector<int64_t> prefixes = lengths(bytes, count, used, "DELTA_BYTE_ARRAY prefix", budget);
  std::vector<std::string> suffixes;
  decode_delta_length_byte_array(bytes.subspan(used), count, suffixes, budget);
  // A prefix repeats bytes of the previous value without storing them, so a few bytes of page
  // can spell values of any length: their total is charged before the first is built.
  uint64_t text = 0;
  size_t previous = 0;
  for (size_t i = 0; i < count; ++i) {
    const auto prefix = static_cast<size_t>(prefixes[i]);
    check(prefix <= previous, "DELTA_BYTE_ARRAY prefix of ", prefix, " bytes is longer than the previous value");
    previous = prefix + suffixes[i].size();
    text += previous;  // no overflow: each value is at most all the suffixes together
  }
  budget.take(count * sizeof(std::string) + text, "decoding DELTA_BYTE_ARRAY values");
  const size_t start = out.size();
  for (size_t i = 0; i < count; ++i) {
    std::string value = i == 0 ? std::string() : out[start + i - 1].substr(0, static_cast<size_t>(prefixes[i]));
    value += suffixes[i];
    out.push_back(std::move(value));
  }
}

}  // namespace fibertune::parquet
