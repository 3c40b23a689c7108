// Page compression codecs. SNAPPY, ZSTD and GZIP each come from an optional system library
// (libsnappy, libzstd, zlib); a build without one reports that codec as unavailable.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <string_view>

#include "io/parquet/types.h"

namespace fibertune::parquet {

// Whether this build can compress and decompress `codec` (UNCOMPRESSED always).
bool codec_available(Codec codec);

// SNAPPY when this build has libsnappy (what pyarrow writes by default), else UNCOMPRESSED.
Codec default_codec();

// Decompresses a page body into exactly `uncompressed_size` bytes, a size that comes from the
// page header and is not trusted: GZIP and ZSTD decompress into a buffer that grows with their
// actual output, and a SNAPPY length header is refused when the data is too short to expand to
// it. Throws fibertune::Error naming the codec when it is unavailable in this build ("... built
// without libsnappy"), when the data is corrupt, or when it does not expand to
// `uncompressed_size` bytes.
std::string decompress(Codec codec, std::span<const uint8_t> data, size_t uncompressed_size);

// Compresses a page body. Throws fibertune::Error when `codec` is unavailable in this build.
std::string compress(Codec codec, std::string_view data);

}  // namespace fibertune::parquet
