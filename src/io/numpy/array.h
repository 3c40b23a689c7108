// An n-dimensional NumPy array held in memory: dtype, shape and C-order little-endian bytes.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "core/error.h"
#include "io/numpy/dtype.h"

namespace fibertune::numpy {

class Array {
 public:
  // A 0-d float64 array holding 0.0.
  Array();
  // A zero-filled array. Throws fibertune::Error on a negative dimension or a byte size that
  // overflows 64 bits.
  Array(DType dtype, std::vector<int64_t> shape);
  // Takes `bytes` (C order, little-endian); throws unless it holds exactly numel * itemsize.
  Array(DType dtype, std::vector<int64_t> shape, std::vector<std::byte> bytes);

  // Copies `values` (C order) into a new array; throws unless their count matches `shape`.
  template <typename T>
  static Array from_values(std::vector<int64_t> shape, std::span<const T> values) {
    const auto* first = reinterpret_cast<const std::byte*>(values.data());
    return Array(dtype_of<T>(), std::move(shape), std::vector<std::byte>(first, first + values.size_bytes()));
  }

  DType dtype() const { return dtype_; }
  const std::vector<int64_t>& shape() const { return shape_; }
  size_t ndim() const { return shape_.size(); }
  // Number of elements: the product of the shape (1 for a 0-d array).
  int64_t numel() const { return numel_; }
  std::span<const std::byte> bytes() const { return bytes_; }
  std::span<std::byte> mutable_bytes() { return bytes_; }

  // The elements viewed as T; throws "array is <f8, not <f4" style errors on a dtype mismatch.
  template <typename T>
  std::span<const T> values() const {
    check_dtype(dtype_of<T>());
    return {reinterpret_cast<const T*>(bytes_.data()), static_cast<size_t>(numel_)};
  }
  template <typename T>
  std::span<T> mutable_values() {
    check_dtype(dtype_of<T>());
    return {reinterpret_cast<T*>(bytes_.data()), static_cast<size_t>(numel_)};
  }
  // The only element of a one-element array (0-d or not), like ndarray.item().
  template <typename T>
  T item() const {
    check(numel_ == 1, "array of shape ", shape_string(), " has ", numel_, " elements, item() needs exactly one");
    return values<T>()[0];
  }
  // Every element converted to double (exact for all dtypes but 64-bit integers above 2^53).
  std::vector<double> to_doubles() const;

  // "(3, 4)", "(3,)" or "()", as Python prints a shape.
  std::string shape_string() const;

  friend bool operator==(const Array&, const Array&) = default;

 private:
  void check_dtype(DType expected) const;

  DType dtype_ = DType::kFloat64;
  std::vector<int64_t> shape_;
  int64_t numel_ = 1;
  std::vector<std::byte> bytes_;
};

// numel of `shape`; throws "CONTEXT: ..." on a negative dimension or when numel * itemsize
// would not fit in 63 bits.
int64_t checked_numel(std::span<const int64_t> shape, size_t itemsize, const std::string& context);

// Throws "CONTEXT: shape has N dimensions, more than M (the npy_max_dims limit; ...)" when a
// shape read from a file has more dimensions than limits().npy_max_dims (NumPy's own bound).
void check_ndim(size_t ndim, const std::string& context);

// "(3, 4)", "(3,)" or "()", as Python prints a shape tuple.
std::string shape_string(std::span<const int64_t> shape);

// Calls visit(f) for the elements of an array of `shape` (already checked by checked_numel) in
// C order, where f is the element's index in the Fortran-order layout. Size-1 dimensions move
// neither index, so they are dropped first: every dimension left has at least 2 entries, which
// makes the odometer's carries O(1) per element on average, so the walk is linear in numel
// however many dimensions the shape has.
template <typename Visit>
void for_each_fortran_index(std::span<const int64_t> shape, Visit visit) {
  std::vector<int64_t> dims;
  std::vector<int64_t> strides;  // Fortran strides in elements
  int64_t stride = 1;
  for (int64_t dim : shape) {
    if (dim == 0) return;
    if (dim != 1) {
      dims.push_back(dim);
      strides.push_back(stride);
    }
    stride *= dim;
  }
  std::vector<int64_t> index(dims.size(), 0);
  int64_t source = 0;
  for (int64_t i = 0; i < stride; ++i) {
    visit(source);
    for (size_t k = dims.size(); k-- > 0;) {
      source += strides[k];
      if (++index[k] < dims[k]) break;
      source -= strides[k] * dims[k];
      index[k] = 0;
    }
  }
}

// Converts IEEE half-precision bits to float.
float half_to_float(uint16_t bits);

}  // namespace fibertune::numpy
