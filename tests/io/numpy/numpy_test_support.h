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
    case DType::kBool: return i % 2 == 0 ? 1.0 : 0.0;
    case DType::kInt8:
    case DType::kInt16:
    case DType::kInt32:
    case DType::kInt64: return i - 2;
    case DType::kUInt8:
    case DType::kUInt16:
    case DType::kUInt32:
    case DType::kUInt64: return i * 40;
    case DType::kFloat16:
    case DType::kFloat32:
    case DType::kFloat64: return (i - 2) * 0.5;
  }
  return 0;
}

// One-line error matching, shared with the other tests' helpers.
using fibertune::testing::expect_error;

}  // namespace fibertune::numpy::testing
