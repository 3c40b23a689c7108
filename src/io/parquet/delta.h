// The delta encodings, read only (our writer uses PLAIN): DELTA_BINARY_PACKED for INT32/INT64,
// and DELTA_LENGTH_BYTE_ARRAY / DELTA_BYTE_ARRAY, which arrow-rs writes for strings in data pages
// v2 when dictionaries are off. ref: parquet-format Encodings.md, "Delta Encoding", "Delta-length
// byte array", "Delta Strings"
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

namespace fibertune::parquet {

class Budget;

// Appends `count` values decoded from `bytes` to `out`; the caller charges them (8 bytes each)
// to its budget first. Arithmetic wraps as the format asks, so
// INT32 columns narrow each value afterwards. Throws fibertune::Error on a malformed header
// (block size not a multiple of 128, miniblock size not a multiple of 32), a miniblock bit width
// above 64, fewer encoded values than `count`, or data that runs past the end. Returns the bytes
// used when `count` is the number of values the header declares.
size_t decode_delta_binary_packed(std::span<const uint8_t> bytes, size_t count, std::vector<int64_t>& out);

// Appends `count` byte arrays: delta-packed lengths, then the concatenated bytes. Throws
// fibertune::Error on negative lengths or lengths beyond the data; OverBudget when `budget`
// cannot take the lengths or the strings, which it is charged for before they are allocated.
void decode_delta_length_byte_array(std::span<const uint8_t> bytes, size_t count, std::vector<std::string>& out,
                                    Budget& budget);

// Appends `count` byte arrays stored as delta-packed prefix lengths (shared with the previous
// value) and DELTA_LENGTH_BYTE_ARRAY suffixes, charging `budget` likewise. Throws
// fibertune::Error on a prefix longer than the previous value or the errors above.
void decode_delta_byte_array(std::span<const uint8_t> bytes, size_t count, std::vector<std::string>& out,
                             Budget& budget);

}  // namespace fibertune::parquet
