// PLAIN encoding of values, and the typed value vectors the decoders fill.
// ref: parquet-format Encodings.md, "Plain: (PLAIN = 0)"
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>

#include "io/parquet/column.h"
#include "io/parquet/types.h"

namespace fibertune::parquet {

// An empty vector of the alternative that holds `type`; throws for INT96 (unsupported).
Values empty_values(PhysicalType type);

// The number of values in `values`, whatever their type.
size_t value_count(const Values& values);

class Budget;

// Appends `count` PLAIN values to `out` (which holds the alternative for `type`), charging
// `budget` for them first. type_length is the width of FIXED_LEN_BYTE_ARRAY values. Throws
// fibertune::Error when the bytes run out, OverBudget when the budget does.
void decode_plain(std::span<const uint8_t> bytes, PhysicalType type, int32_t type_length, size_t count, Values& out,
                  Budget& budget);

// Appends the PLAIN encoding of values[i] for i in [begin, end) where mask is empty or
// mask[i] != 0.
void encode_plain(const Values& values, size_t begin, size_t end, std::span<const uint8_t> mask, std::string& out);

}  // namespace fibertune::parquet
