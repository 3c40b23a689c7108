#include "io/numpy/dtype.h"

#include <array>

#include "core/error.h"

namespace fibertune::numpy {

namespace {

struct DTypeInfo {
  DType dtype;
  std::string_view typestr;  // kind + size, as in a descr without its byte order
  size_t size;
};

constexpr std::array<DTypeInfo, 12> kDTypes{{
    {DType::kBool, "b1", 1},
    {DType::kInt8, "i1", 1},
    {DType::kInt16, "i2", 2},
    {DType::kInt32, "i4", 4},
    {DType::kInt64, "i8", 8},
    {DType::kUInt8, "u1", 1},
    {DType::kUInt16, "u2", 2},
    {DType::kUInt32, "u4", 4},
    {DType::kUInt64, "u8", 8},
    {DType::kFloat16, "f2", 2},
    {DType::kFloat32, "f4", 4},
    {DType::kFloat64, "f8", 8},
}};

constexpr std::array<std::string_view, 12> kDescrs{"|b1", "|i1", "<i2", "<i4", "<i8", "|u1",
                                                   "<u2", "<u4", "<u8", "<f2", "<f4", "<f8"};

const DTypeInfo& info(DType dtype) { return kDTypes[static_cast<size_t>(dtype)]; }

}  // namespace

size_t dtype_size(DType dtype) { return info(dtype).size; }

std::string_view dtype_descr(DType dtype) { return kDescrs[static_cast<size_t>(dtype)]; }

ParsedDescr parse_typestr(std::string_view typestr, char byte_order, const std::string& context) {
  for (const DTypeInfo& candidate : kDTypes) {
    if (candidate.typestr != typestr) continue;
    switch (byte_order) {
      case '<':
      case '|':
      case '=':  // native, and fibertune hosts are little-endian (checked in array.cpp)
        return {candidate.dtype, false};
      case '>': return {candidate.dtype, candidate.size > 1};
      default: break;
    }
  }
  fail(context, ": unsupported dtype '", byte_order, typestr,
       "' (supported: b1 i1 i2 i4 i8 u1 u2 u4 u8 f2 f4 f8, either byte order)");
}

ParsedDescr parse_descr(std::string_view descr, const std::string& context) {
  if (descr.size() < 2) fail(context, ": unsupported dtype '", descr, "'");
  return parse_typestr(descr.substr(1), descr[0], context);
}

}  // namespace fibertune::numpy
