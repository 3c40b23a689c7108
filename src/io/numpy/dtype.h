// NumPy element types that fibertune reads and writes, and their `descr` strings.
//
// ref: numpy.lib.format — an array's `descr` is its dtype.str: a byte-order character
// ('<' little, '>' big, '|' not applicable, '=' native) followed by a kind character and the
// item size in bytes, e.g. "<f4", "|u1", ">i8".
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

namespace fibertune::numpy {

enum class DType {
  kBool,
  kInt8,
  kInt16,
  kInt32,
  kInt64,
  kUInt8,
  kUInt16,
  kUInt32,
  kUInt64,
  kFloat16,
  kFloat32,
  kFloat64
};

// Bytes per element.
size_t dtype_size(DType dtype);
// The little-endian descr NumPy writes for this dtype: "|b1", "<i4", "<f8", ...
std::string_view dtype_descr(DType dtype);

// A dtype as read from a file: the element type and whether its bytes are big-endian.
struct ParsedDescr {
  DType dtype = DType::kFloat64;
  bool big_endian = false;
};

// Parses a descr such as "<f4" or ">u2" (the byte orders '|' and '=' mean little-endian here).
// Throws fibertune::Error "CONTEXT: unsupported dtype 'X' (supported: ...)" otherwise.
ParsedDescr parse_descr(std::string_view descr, const std::string& context);

// The kind+size part of a descr ("f4", "b1") as NumPy's pickled dtype carries it, with the
// byte order given separately ('<', '>', '|', '='); throws like parse_descr.
ParsedDescr parse_typestr(std::string_view typestr, char byte_order, const std::string& context);

// The C++ element type of each dtype; float16 has none (read it through Array::to_doubles).
template <typename T>
constexpr DType dtype_of();
template <>
constexpr DType dtype_of<bool>() {
  return DType::kBool;
}
template <>
constexpr DType dtype_of<int8_t>() {
  return DType::kInt8;
}
template <>
constexpr DType dtype_of<int16_t>() {
  return DType::kInt16;
}
template <>
constexpr DType dtype_of<int32_t>() {
  return DType::kInt32;
}
template <>
constexpr DType dtype_of<int64_t>() {
  return DType::kInt64;
}
template <>
constexpr DType dtype_of<uint8_t>() {
  return DType::kUInt8;
}
template <>
constexpr DType dtype_of<uint16_t>() {
  return DType::kUInt16;
}
template <>
constexpr DType dtype_of<uint32_t>() {
  return DType::kUInt32;
}
template <>
constexpr DType dtype_of<uint64_t>() {
  return DType::kUInt64;
}
template <>
constexpr DType dtype_of<float>() {
  return DType::kFloat32;
}
template <>
constexpr DType dtype_of<double>() {
  return DType::kFloat64;
}

}  // namespace fibertune::numpy
