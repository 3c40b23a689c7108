// Helpers shared by the numpy tests: fixture paths, byte conversions and error matching.
#pragma once

#include <gtest/gtest.h>

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

#include "core/limits.h"
#include "io/numpy/dtype.h"
#include "support/test_support.h"

namespace fibertune::numpy::testing {

// A file written by tests/fixtures/numpy/make_fixtures.py.
inline std::filesystem::path fixture(std::string_view name) {
  return std::filesystem::path(FIBERTUNE_TEST_DATA_DIR) / "numpy" / name;
}

inline std::vector<std::byte> to_bytes(std::string_view text) {
  const auto* first = reinterpret_cast<const std::byte*>(text.data());
  return {first, first + text.size()};
}

inline std::string to_string(const std::vector<std::byte>& bytes) {
  return {reinterpret_cast<const char*>(bytes.data()), bytes.size()};
}

// Element i of the fixtures' 2x3 dtype arrays (make_fixtures.py: values()).
inline double fixture_value(DType dtype, int i) {
  switch (dtype) {
    case DType::Bool: return i % 2 == 0 ? 1.0 : 0.0;
    case DType::Int8: case DType::Int16: case DType::Int32: case DType::Int64: return i - 2;
    case DType::UInt8: case DType::UInt16: case DType::UInt32: case DType::UInt64: return i * 40;
    case DType::Float16: case DType::Float32: case DType::Float64: return (i - 2) * 0.5;
  }
  return 0;
}

// One-line error matching, shared with the other tests' helpers.
using fibertune::testing::expect_error;

}  // namespace fibertune::numpy::testing
