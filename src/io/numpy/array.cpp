#include "io/numpy/array.h"

#include <bit>
#include <cmath>
#include <cstring>
#include <limits>

#include "core/limits.h"

namespace fibertune::numpy {

// Array bytes are little-endian and are viewed in place as C++ types.
static_assert(std::endian::native == std::endian::little, "numpy I/O assumes little-endian");

int64_t checked_numel(std::span<const int64_t> shape, size_t itemsize, const std::string& context) {
  constexpr auto kMax = std::numeric_limits<int64_t>::max();
  // The product of the non-zero dimensions must fit even when a zero makes numel 0, so that
  // every shape we accept can also be written back.
  int64_t nonzero = 1;
  bool empty = false;
  for (int64_t dim : shape) {
    check(dim >= 0, context, ": negative dimension ", dim, " in shape");
    if (dim == 0) {
      empty = true;
      continue;
    }
    check(dim <= kMax / nonzero, context, ": shape has more elements than fit in 64 bits");
    nonzero *= dim;
  }
  check(nonzero <= kMax / static_cast<int64_t>(itemsize), context, ": shape's byte size does not fit in 64 bits");
  return empty ? 0 : nonzero;
}

void check_ndim(size_t ndim, const std::string& context) {
  const uint64_t max_dims = limits().npy_max_dims;
  check(ndim <= max_dims, context, ": shape has ", ndim, " dimensions, more than ", max_dims,
        limit_hint("npy_max_dims"));
}

Array::Array() : bytes_(sizeof(double)) {}

Array::Array(DType dtype, std::vector<int64_t> shape)
    : dtype_(dtype),
      shape_(std::move(shape)),
      numel_(checked_numel(shape_, dtype_size(dtype), "array")),
      bytes_(static_cast<size_t>(numel_) * dtype_size(dtype)) {}

Array::Array(DType dtype, std::vector<int64_t> shape, std::vector<std::byte> bytes)
    : dtype_(dtype),
      shape_(std::move(shape)),
      numel_(checked_numel(shape_, dtype_size(dtype), "array")),
      bytes_(std::move(bytes)) {
  check(bytes_.size() == static_cast<size_t>(numel_) * dtype_size(dtype_), "array: shape ", shape_string(), " of ",
        dtype_descr(dtype_), " needs ", numel_ * dtype_size(dtype_), " bytes, got ", bytes_.size());
}

void Array::check_dtype(DType expected) const {
  check(expected == dtype_, "array is ", dtype_descr(dtype_), ", not ", dtype_descr(expected));
}

std::string shape_string(std::span<const int64_t> shape) {
  std::string out = "(";
  for (size_t i = 0; i < shape.size(); ++i) {
    if (i > 0) out += ", ";
    out += std::to_string(shape[i]);
  }
  if (shape.size() == 1) out += ",";
  return out + ")";
}

std::string Array::shape_string() const { return numpy::shape_string(shape_); }

float half_to_float(uint16_t bits) {
  const int sign = (bits >> 15) ? -1 : 1;
  const int exponent = (bits >> 10) & 0x1f;
  const int mantissa = bits & 0x3ff;
  // ref: IEEE 754 binary16 — exponent 0 is subnormal, 31 is infinity/NaN.
  if (exponent == 0) return static_cast<float>(sign * std::ldexp(mantissa, -24));
  if (exponent == 31) {
    return mantissa == 0 ? static_cast<float>(sign) * std::numeric_limits<float>::infinity()
                         : std::numeric_limits<float>::quiet_NaN();
  }
  return static_cast<float>(sign * std::ldexp(mantissa + 1024, exponent - 25));
}

namespace {

template <typename T>
void append_as_doubles(std::span<const std::byte> bytes, std::vector<double>& out) {
  for (size_t offset = 0; offset < bytes.size(); offset += sizeof(T)) {
    T value;
    std::memcpy(&value, bytes.data() + offset, sizeof(T));
    out.push_back(static_cast<double>(value));
  }
}

}  // namespace

std::vector<double> Array::to_doubles() const {
  std::vector<double> out;
  out.reserve(static_cast<size_t>(numel_));
  switch (dtype_) {
    case DType::kBool: append_as_doubles<uint8_t>(bytes_, out); break;
    case DType::kInt8: append_as_doubles<int8_t>(bytes_, out); break;
    case DType::kInt16: append_as_doubles<int16_t>(bytes_, out); break;
    case DType::kInt32: append_as_doubles<int32_t>(bytes_, out); break;
    case DType::kInt64: append_as_doubles<int64_t>(bytes_, out); break;
    case DType::kUInt8: append_as_doubles<uint8_t>(bytes_, out); break;
    case DType::kUInt16: append_as_doubles<uint16_t>(bytes_, out); break;
    case DType::kUInt32: append_as_doubles<uint32_t>(bytes_, out); break;
    case DType::kUInt64: append_as_doubles<uint64_t>(bytes_, out); break;
    case DType::kFloat16:
      for (size_t offset = 0; offset < bytes_.size(); offset += 2) {
        uint16_t bits;
        std::memcpy(&bits, bytes_.data() + offset, 2);
        out.push_back(half_to_float(bits));
      }
      break;
    case DType::kFloat32: append_as_doubles<float>(bytes_, out); break;
    case DType::kFloat64: append_as_doubles<double>(bytes_, out); break;
  }
  return out;
}

}  // namespace fibertune::numpy
