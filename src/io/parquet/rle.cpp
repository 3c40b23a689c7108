#include "io/parquet/rle.h"

#include <algorithm>

#include "core/error.h"

namespace fibertune::parquet {

int bit_width_for(uint64_t max_value) {
  int width = 0;
  while (max_value != 0) {
    ++width;
    max_value >>= 1;
  }
  return width;
}

void decode_rle_hybrid(std::span<const uint8_t> bytes, int bit_width, size_t count, std::vector<uint32_t>& out) {
  check(bit_width >= 0 && bit_width <= 32, "RLE bit width ", bit_width, " is not in 0..32");
  size_t pos = 0;
  size_t left = count;
  // Grown geometrically: `out` gathers the levels of a whole chunk's pages, and an exact reserve
  // per page would copy everything before it each time. The caller has charged `count` already.
  if (out.capacity() - out.size() < count) out.reserve(std::max(out.size() + count, 2 * out.capacity()));
  while (left > 0) {
    check(pos < bytes.size(), "RLE data ends after ", count - left, " of ", count, " values");
    uint64_t header = 0;
    for (int shift = 0;; shift += 7) {
      check(shift < 64 && pos < bytes.size(), "RLE run header is truncated or too long");
      const uint8_t b = bytes[pos++];
      header |= static_cast<uint64_t>(b & 0x7f) << shift;
      if ((b & 0x80) == 0) break;
    }
    if ((header & 1) == 0) {
      // ref: rle-run := <rle-header: count << 1> <value, ceil(bit-width/8) bytes little-endian>
      const size_t value_bytes = static_cast<size_t>(bit_width + 7) / 8;
      check(value_bytes <= bytes.size() - pos, "RLE run value runs past the end of the data");
      uint32_t value = 0;
      for (size_t i = 0; i < value_bytes; ++i) value |= static_cast<uint32_t>(bytes[pos + i]) << (8 * i);
      pos += value_bytes;
      const size_t take = static_cast<size_t>(std::min<uint64_t>(header >> 1, left));
      out.insert(out.end(), take, value);
      left -= take;
    } else {
      // ref: bit-packed-run := <header: groups << 1 | 1> <groups * 8 values, LSB first>
      const uint64_t groups = header >> 1;
      const uint64_t run_values = groups * 8;
      const size_t take = static_cast<size_t>(std::min<uint64_t>(run_values, left));
      const size_t needed = (take * static_cast<size_t>(bit_width) + 7) / 8;
      check(needed <= bytes.size() - pos, "bit-packed run of ", take, " values runs past the end of the data");
      const uint8_t* data = bytes.data() + pos;
      for (size_t i = 0; i < take; ++i) {
        uint64_t bit = i * static_cast<uint64_t>(bit_width);
        uint32_t value = 0;
        for (int b = 0; b < bit_width; ++b, ++bit) {
          value |= static_cast<uint32_t>((data[bit >> 3] >> (bit & 7)) & 1) << b;
        }
        out.push_back(value);
      }
      // A final run may be shorter than its declared groups; it ends the data anyway.
      pos += static_cast<size_t>(std::min<uint64_t>(groups * static_cast<uint64_t>(bit_width), bytes.size() - pos));
      left -= take;
    }
  }
}

namespace {

void put_varint(uint64_t value, std::string& out) {
  while (value >= 0x80) {
    out.push_back(static_cast<char>((value & 0x7f) | 0x80));
    value >>= 7;
  }
  out.push_back(static_cast<char>(value));
}

size_t run_length(std::span<const uint32_t> values, size_t start) {
  size_t end = start + 1;
  while (end < values.size() && values[end] == values[start]) ++end;
  return end - start;
}

}  // namespace

void encode_rle_hybrid(std::span<const uint32_t> values, int bit_width, std::string& out) {
  const size_t value_bytes = static_cast<size_t>(bit_width + 7) / 8;
  size_t i = 0;
  while (i < values.size()) {
    const size_t run = run_length(values, i);
    if (run >= 8) {
      put_varint(static_cast<uint64_t>(run) << 1, out);
      for (size_t b = 0; b < value_bytes; ++b) out.push_back(static_cast<char>(values[i] >> (8 * b)));
      i += run;
      continue;
    }
    // Bit-pack groups of 8 until a long run starts at a group boundary.
    const size_t start = i;
    size_t groups = 0;
    while (i < values.size() && (groups == 0 || run_length(values, i) < 8)) {
      i = std::min(i + 8, values.size());
      ++groups;
    }
    put_varint((static_cast<uint64_t>(groups) << 1) | 1, out);
    std::string packed(groups * static_cast<size_t>(bit_width), '\0');
    for (size_t k = 0; k < i - start; ++k) {
      const uint64_t first_bit = k * static_cast<uint64_t>(bit_width);
      for (int b = 0; b < bit_width; ++b) {
        if ((values[start + k] >> b) & 1) {
          const uint64_t bit = first_bit + static_cast<uint64_t>(b);
          packed[bit >> 3] = static_cast<char>(packed[bit >> 3] | (1 << (bit & 7)));
        }
      }
    }
    out.append(packed);
  }
}

}  // namespace fibertune::parquet
