#include "io/parquet/plain.h"

#include <cstring>
#include <type_traits>

#include "core/error.h"
#include "io/parquet/budget.h"

namespace fibertune::parquet {

Values empty_values(PhysicalType type) {
  switch (type) {
    case PhysicalType::kBoolean: return std::vector<uint8_t>{};
    case PhysicalType::kInt32: return std::vector<int32_t>{};
    case PhysicalType::kInt64: return std::vector<int64_t>{};
    case PhysicalType::kFloat: return std::vector<float>{};
    case PhysicalType::kDouble: return std::vector<double>{};
    case PhysicalType::kByteArray:
    case PhysicalType::kFixedLenByteArray: return std::vector<std::string>{};
    default: fail("physical type ", to_string(type), " is not supported");
  }
}

size_t value_count(const Values& values) {
  return std::visit([](const auto& v) { return v.size(); }, values);
}

namespace {

template <typename T>
void decode_fixed(std::span<const uint8_t> bytes, size_t count, std::vector<T>& out, Budget& budget) {
  check(count <= bytes.size() / sizeof(T), "PLAIN data holds ", bytes.size(), " bytes, fewer than ", count,
        " values of ", sizeof(T), " bytes");
  budget.take(count, sizeof(T), "decoding PLAIN values");
  if (count == 0) return;  // memcpy must not see the null data() of an empty vector
  const size_t start = out.size();
  out.resize(start + count);
  std::memcpy(out.data() + start, bytes.data(), count * sizeof(T));  // little-endian host
}

// ref: a 4-byte little-endian length, then the bytes.
void decode_byte_arrays(std::span<const uint8_t> bytes, size_t count, std::vector<std::string>& v, Budget& budget) {
  check(count <= bytes.size() / 4, "PLAIN data holds ", bytes.size(), " bytes, fewer than ", count,
        " BYTE_ARRAY values of at least 4 bytes");
  // The values' text is at most what the bytes hold besides the lengths.
  budget.take(count * sizeof(std::string) + (bytes.size() - 4 * count), "decoding PLAIN BYTE_ARRAY values");
  size_t pos = 0;
  for (size_t i = 0; i < count; ++i) {
    check(bytes.size() - pos >= 4, "PLAIN BYTE_ARRAY value ", i, " of ", count, " lacks its length");
    uint32_t length = 0;
    std::memcpy(&length, bytes.data() + pos, 4);
    pos += 4;
    check(length <= bytes.size() - pos, "PLAIN BYTE_ARRAY value ", i, " of ", length,
          " bytes runs past the end of the page");
    v.emplace_back(reinterpret_cast<const char*>(bytes.data() + pos), length);
    pos += length;
  }
}

}  // namespace

void decode_plain(std::span<const uint8_t> bytes, PhysicalType type, int32_t type_length, size_t count, Values& out,
                  Budget& budget) {
  switch (type) {
    case PhysicalType::kBoolean: {
      // ref: booleans are bit-packed, LSB first.
      check(count <= bytes.size() * 8, "PLAIN data holds ", bytes.size(), " bytes, fewer than ", count, " booleans");
      budget.take(count, 1, "decoding PLAIN booleans");
      auto& v = std::get<std::vector<uint8_t>>(out);
      for (size_t i = 0; i < count; ++i) v.push_back((bytes[i >> 3] >> (i & 7)) & 1);
      return;
    }
    case PhysicalType::kInt32: return decode_fixed(bytes, count, std::get<std::vector<int32_t>>(out), budget);
    case PhysicalType::kInt64: return decode_fixed(bytes, count, std::get<std::vector<int64_t>>(out), budget);
    case PhysicalType::kFloat: return decode_fixed(bytes, count, std::get<std::vector<float>>(out), budget);
    case PhysicalType::kDouble: return decode_fixed(bytes, count, std::get<std::vector<double>>(out), budget);
    case PhysicalType::kByteArray:
      return decode_byte_arrays(bytes, count, std::get<std::vector<std::string>>(out), budget);
    case PhysicalType::kFixedLenByteArray: {
      check(type_length > 0, "FIXED_LEN_BYTE_ARRAY column has type_length ", type_length);
      const auto width = static_cast<size_t>(type_length);
      check(count <= bytes.size() / width, "PLAIN data holds ", bytes.size(), " bytes, fewer than ", count,
            " values of ", width, " bytes");
      budget.take(count, sizeof(std::string) + width, "decoding PLAIN FIXED_LEN_BYTE_ARRAY values");
      auto& v = std::get<std::vector<std::string>>(out);
      for (size_t i = 0; i < count; ++i) v.emplace_back(reinterpret_cast<const char*>(bytes.data() + i * width), width);
      return;
    }
    default: fail("physical type ", to_string(type), " is not supported");
  }
}

void encode_plain(const Values& values, size_t begin, size_t end, std::span<const uint8_t> mask, std::string& out) {
  std::visit(
      [&](const auto& v) {
        using T = typename std::decay_t<decltype(v)>::value_type;
        if constexpr (std::is_same_v<T, uint8_t>) {
          size_t bit = 0;
          for (size_t i = begin; i < end; ++i) {
            if (!mask.empty() && mask[i] == 0) continue;
            if ((bit & 7) == 0) out.push_back('\0');
            if (v[i] != 0) out.back() = static_cast<char>(out.back() | (1 << (bit & 7)));
            ++bit;
          }
        } else if constexpr (std::is_same_v<T, std::string>) {
          for (size_t i = begin; i < end; ++i) {
            if (!mask.empty() && mask[i] == 0) continue;
            const auto length = static_cast<uint32_t>(v[i].size());
            out.append(reinterpret_cast<const char*>(&length), 4);
            out.append(v[i]);
          }
        } else {
          for (size_t i = begin; i < end; ++i) {
            if (!mask.empty() && mask[i] == 0) continue;
            out.append(reinterpret_cast<const char*>(&v[i]), sizeof(T));
          }
        }
      },
      values);
}

}  // namespace fibertune::parquet
