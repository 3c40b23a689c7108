// Reading HDF5 files (LIBERO's demonstration files) through libhdf5's C API: groups, datasets
// and their attributes. Read-only; torch-free.
//
// Object paths are relative to the root group with '/' separators, e.g. "data/demo_0/obs/
// agentview_rgb"; "" and "/" name the root. libhdf5's own error printing is switched off
// (H5Eset_auto2) and every failure is a fibertune::Error with one line
// "FILE: OBJECT: what went wrong (libhdf5: innermost message)". In a build without libhdf5
// (Debian: libhdf5-dev) opening a file throws a fibertune::Error saying HDF5 support was not
// built; available() tells callers and tests beforehand.
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <span>
#include <string>
#include <string_view>
#include <vector>

namespace fibertune::hdf5 {

// Whether this build reads HDF5 (false when libhdf5 was not found at configure time).
bool available();

enum class ObjectKind { kMissing, kGroup, kDataset, kOther };

// Element types as stored; kOther is anything else (compound, enum (h5py's bool), opaque, ...).
enum class ElementType {
  kInt8,
  kInt16,
  kInt32,
  kInt64,
  kUInt8,
  kUInt16,
  kUInt32,
  kUInt64,
  kFloat32,
  kFloat64,
  kString,
  kOther
};

// "int8" ... "float64", "string", "other": as errors name them.
std::string_view element_type_name(ElementType type);

// The C++ element type of each numeric ElementType, for File::read<T>.
template <typename T>
constexpr ElementType element_type_of();
template <>
constexpr ElementType element_type_of<int8_t>() {
  return ElementType::kInt8;
}
template <>
constexpr ElementType element_type_of<int16_t>() {
  return ElementType::kInt16;
}
template <>
constexpr ElementType element_type_of<int32_t>() {
  return ElementType::kInt32;
}
template <>
constexpr ElementType element_type_of<int64_t>() {
  return ElementType::kInt64;
}
template <>
constexpr ElementType element_type_of<uint8_t>() {
  return ElementType::kUInt8;
}
template <>
constexpr ElementType element_type_of<uint16_t>() {
  return ElementType::kUInt16;
}
template <>
constexpr ElementType element_type_of<uint32_t>() {
  return ElementType::kUInt32;
}
template <>
constexpr ElementType element_type_of<uint64_t>() {
  return ElementType::kUInt64;
}
template <>
constexpr ElementType element_type_of<float>() {
  return ElementType::kFloat32;
}
template <>
constexpr ElementType element_type_of<double>() {
  return ElementType::kFloat64;
}

struct DatasetInfo {
  ElementType type = ElementType::kOther;
  size_t element_size = 0;     // bytes per element as stored (a fixed string's length)
  std::vector<int64_t> shape;  // [] for a scalar dataspace

  // Product of the shape (1 for a scalar).
  int64_t numel() const;
};

// An attribute's value: strings for string attributes, numbers otherwise, C order.
struct Attribute {
  std::string label;  // "FILE: OBJECT: attribute 'NAME'", for errors
  ElementType type = ElementType::kOther;
  std::vector<int64_t> shape;        // [] for a scalar
  std::vector<std::string> strings;  // type kString (fixed-length ones without their padding)
  std::vector<double> numbers;       // numeric types, every element as double
  std::vector<int64_t> integers;     // integer types, exact (uint64 above 2^63 saturates)

  // The one string of a scalar or one-element string attribute (h5py writes str as
  // variable-length UTF-8, np.bytes_ as fixed-length); throws "LABEL is TYPE of shape S, not a
  // string" otherwise.
  const std::string& as_string() const;
  // The one element of a numeric attribute; throws "LABEL ... not a number" otherwise.
  double as_number() const;
  // The one element of an integer attribute; throws "LABEL ... not an integer" otherwise.
  int64_t as_int() const;
};

// An HDF5 file opened read-only. Not copyable; movable. Calls from several threads are
// allowed when libhdf5 is built thread-safe (Debian's is); they serialise inside libhdf5.
class File {
 public:
  // Opens `path`. Throws "PATH: ..." when the file is missing, not HDF5 (no superblock
  // signature), truncated, or otherwise unreadable by libhdf5.
  explicit File(const std::filesystem::path& path);
  ~File();
  File(File&&) noexcept;
  File& operator=(File&&) noexcept;

  const std::filesystem::path& path() const { return path_; }

  // What `object` is; kMissing when it or any group on the way does not exist.
  ObjectKind kind(std::string_view object) const;
  bool has(std::string_view object) const { return kind(object) != ObjectKind::kMissing; }

  // Names (not paths) of the direct members of group `group`, in libhdf5's name order
  // (byte-wise: "demo_10" before "demo_2"). Throws "PATH: GROUP: ..." when it is not a group.
  std::vector<std::string> children(std::string_view group) const;
  // Only the members that are groups / datasets.
  std::vector<std::string> groups(std::string_view group) const;
  std::vector<std::string> datasets(std::string_view group) const;

  // Attribute names of a group or dataset, in name order.
  std::vector<std::string> attribute_names(std::string_view object) const;
  bool has_attribute(std::string_view object, std::string_view name) const;
  // Reads one attribute. Throws "PATH: OBJECT: no attribute 'NAME' (has: ...)" when absent,
  // or names the attribute on an unsupported type or a read failure.
  Attribute attribute(std::string_view object, std::string_view name) const;

  // Type and shape of dataset `object`; throws "PATH: OBJECT: ..." when it is not a dataset.
  DatasetInfo dataset_info(std::string_view object) const;

  // Reads all of dataset `object` into `out` (numel * sizeof element of `as`), converting to
  // `as` in libhdf5 (any byte order; float64 -> float32; a wider integer to a narrower one
  // saturates). Refused with an error naming both types: strings, kOther, and floats read as
  // integers (that would truncate silently). Also throws when `out` has the wrong size or the
  // data cannot be read (a truncated or corrupt file).
  void read_into(std::string_view object, ElementType as, std::span<std::byte> out) const;

  // read_into() a new vector of T.
  template <typename T>
  std::vector<T> read(std::string_view object) const {
    std::vector<T> values(static_cast<size_t>(dataset_info(object).numel()));
    read_into(object, element_type_of<T>(), std::as_writable_bytes(std::span<T>(values.data(), values.size())));
    return values;
  }

  // Every element of a string dataset (variable- or fixed-length), C order.
  std::vector<std::string> read_strings(std::string_view object) const;

 private:
  class Impl;
  std::filesystem::path path_;
  std::unique_ptr<Impl> impl_;
};

}  // namespace fibertune::hdf5
