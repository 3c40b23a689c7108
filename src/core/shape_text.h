// How every message prints a shape: "[2, 3]", "[]" for a scalar (as c10::str prints a
// tensor's sizes). NumPy-format errors keep the tuple spelling of the .npy header instead
// (io/numpy/array.h shape_string).
#pragma once

#include <cstdint>
#include <span>
#include <string>

namespace fibertune {

inline std::string shape_text(std::span<const int64_t> shape) {
  std::string out = "[";
  for (size_t i = 0; i < shape.size(); ++i) out += (i ? ", " : "") + std::to_string(shape[i]);
  return out + "]";
}

}  // namespace fibertune
