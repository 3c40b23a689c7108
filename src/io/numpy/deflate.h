// Raw DEFLATE streams (no zlib or gzip wrapper), as ZIP members store them, and CRC-32.
//
// Built on zlib when CMake found it; otherwise inflate/deflate throw a fibertune::Error saying
// that DEFLATED members need zlib, and everything else keeps working.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

namespace fibertune::numpy {

// Whether this build can inflate and deflate.
bool have_deflate();

// Inflates `compressed` into exactly `size` bytes. Throws "CONTEXT: ..." on corrupt data, a
// stream that ends early or produces more than `size` bytes, or when built without zlib.
std::vector<std::byte> inflate_raw(std::span<const std::byte> compressed, uint64_t size,
                                   const std::string& context);

// Compresses `data` at zlib's default level (what Python's zipfile uses for ZIP_DEFLATED).
// Throws "CONTEXT: ..." when built without zlib.
std::vector<std::byte> deflate_raw(std::span<const std::byte> data, const std::string& context);

// ref: PKWARE APPNOTE 4.4.7 — CRC-32 with the reflected polynomial 0xEDB88320, as zlib's
// crc32(). Pass a previous result as `crc` to continue a running checksum.
uint32_t crc32(std::span<const std::byte> data, uint32_t crc = 0);

}  // namespace fibertune::numpy
