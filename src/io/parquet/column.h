// A column of decoded values: what Reader::read_column returns and Writer::write_row_group takes.
#pragma once

#include <cstdint>
#include <string>
#include <variant>
#include <vector>

#include "core/error.h"

namespace fibertune::parquet {

// One vector per physical type: BOOLEAN as uint8_t (0/1), INT32, INT64, FLOAT, DOUBLE, and
// BYTE_ARRAY / FIXED_LEN_BYTE_ARRAY (strings and binary alike) as std::string.
using Values = std::variant<std::vector<uint8_t>, std::vector<int32_t>, std::vector<int64_t>, std::vector<float>,
                            std::vector<double>, std::vector<std::string>>;

struct Column {
  // Flat columns: one value per row. List columns: the elements of all rows, concatenated.
  // A null row or element holds a default value (0 or "") so that positions stay aligned.
  Values values;
  // List columns only: row r's elements are values[offsets[r] .. offsets[r+1]); size rows+1.
  std::vector<int64_t> offsets;
  // Per row, 1 = present, 0 = null. Empty when no row is null.
  std::vector<uint8_t> validity;
  // List columns only: per element, 1 = present, 0 = null. Empty when no element is null.
  std::vector<uint8_t> element_validity;
  int64_t num_rows = 0;

  bool is_null(int64_t row) const { return !validity.empty() && validity[static_cast<size_t>(row)] == 0; }

  // The values as std::vector<T>; throws fibertune::Error when the column holds another type.
  template <typename T>
  const std::vector<T>& get() const {
    const auto* v = std::get_if<std::vector<T>>(&values);
    check(v != nullptr, "parquet column holds values of another type than requested");
    return *v;
  }
};

}  // namespace fibertune::parquet
