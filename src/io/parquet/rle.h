// The RLE / bit-packed hybrid encoding of definition and repetition levels, dictionary indices
// and RLE booleans. ref: parquet-format Encodings.md, "Run Length Encoding / Bit-Packing Hybrid"
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

namespace fibertune::parquet {

// Appends `count` values of `bit_width` bits (0..32) decoded from `bytes` to `out`. Throws
// fibertune::Error when the runs end before `count` values or a run overruns the bytes.
void decode_rle_hybrid(std::span<const uint8_t> bytes, int bit_width, size_t count, std::vector<uint32_t>& out);

// Appends the hybrid encoding of `values` (each < 2^bit_width) to `out`: runs of 8 or more equal
// values as RLE runs, the rest bit-packed in groups of 8 (the last group padded with zeros).
void encode_rle_hybrid(std::span<const uint32_t> values, int bit_width, std::string& out);

// The number of bits needed for values up to `max_value` (0 for 0).
int bit_width_for(uint64_t max_value);

}  // namespace fibertune::parquet
