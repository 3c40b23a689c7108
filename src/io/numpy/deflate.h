// Raw DEFLATE streams (no zlib or gzip wrapper), as ZIP members store them, and CRC-32.
//
// Built on zlib.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

namespace fibertune::numpy {

// Inflates `compressed` into exactly `size` bytes. Throws "CONTEXT: ..." on corrupt data, a
// stream that ends early or produces more than `size` bytes.
std::vector<std::byte> inflate_raw(std::span<const std::byte> compressed, uint64_t size, const std::string& context);

// ref: PKWARE APPNOTE 4.4.7 — CRC-32 with the reflected polynomial 0xEDB88320 (zlib's
// crc32()). Pass a previous result as `crc` to continue a running checksum.
uint32_t crc32(std::span<const std::byte> data, uint32_t crc = 0);

}  // namespace fibertune::numpy
