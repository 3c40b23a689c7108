// The parts of the HDF5 reader that need no libhdf5: type names and attribute accessors.
#include <string>

#include "core/error.h"
#include "io/hdf5/hdf5.h"

namespace fibertune::hdf5 {
namespace {

std::string describe(const Attribute& a) {
  std::string shape = "[";
  for (size_t i = 0; i < a.shape.size(); ++i) shape += (i ? ", " : "") + std::to_string(a.shape[i]);
  return std::string(element_type_name(a.type)) + " of shape " + shape + "]";
}

bool single(size_t count) { return count == 1; }

}  // namespace

std::string_view element_type_name(ElementType type) {
  switch (type) {
    case ElementType::kInt8: return "int8";
    case ElementType::kInt16: return "int16";
    case ElementType::kInt32: return "int32";
    case ElementType::kInt64: return "int64";
    case ElementType::kUInt8: return "uint8";
    case ElementType::kUInt16: return "uint16";
    case ElementType::kUInt32: return "uint32";
    case ElementType::kUInt64: return "uint64";
    case ElementType::kFloat32: return "float32";
    case ElementType::kFloat64: return "float64";
    case ElementType::kString: return "string";
    case ElementType::kOther: return "other";
  }
  return "other";
}

int64_t DatasetInfo::numel() const {
  int64_t n = 1;
  for (int64_t d : shape) n *= d;
  return n;
}

const std::string& Attribute::as_string() const {
  if (type != ElementType::kString || !single(strings.size())) fail(label, " is ", describe(*this), ", not a string");
  return strings.front();
}

double Attribute::as_number() const {
  if (type == ElementType::kString || !single(numbers.size())) fail(label, " is ", describe(*this), ", not a number");
  return numbers.front();
}

int64_t Attribute::as_int() const {
  if (!single(integers.size())) fail(label, " is ", describe(*this), ", not an integer");
  return integers.front();
}

}  // namespace fibertune::hdf5
