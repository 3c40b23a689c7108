// libFuzzer harness for the Parquet reader: parses the input as a whole file from memory, then
// decodes every column. Any fibertune::Error is an expected rejection; crashes, sanitizer reports
// and other exceptions are bugs.
//
// Every input may decode to 16 MiB here (the decode floor, lowered from 256 MiB), so that inputs
// stay fast and an allocation the decode budget does not cover stands out: run with
// -malloc_limit_mb=200 to report any single allocation past what the budget allows (ZSTD's own
// window buffer, up to 128 MiB, is the one allocation outside it).
#include <cstddef>
#include <cstdint>
#include <string>

#include "core/error.h"
#include "core/limits.h"
#include "io/parquet/reader.h"

extern "C" int LLVMFuzzerInitialize(int* /*argc*/, char*** /*argv*/) {
  fibertune::set_limit("decode_floor_bytes=16777216");
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  try {
    const auto reader =
        fibertune::parquet::Reader::from_buffer(std::string(reinterpret_cast<const char*>(data), size), "fuzz.parquet");
    for (const auto& column : reader.schema()) {
      const bool integer = column.type == fibertune::parquet::PhysicalType::kInt32 ||
                           column.type == fibertune::parquet::PhysicalType::kInt64;
      if (integer) reader.row_groups_overlapping(column.path, 0, 10);
      reader.read_column(column.path);
    }
  } catch (const fibertune::Error&) {}
  return 0;
}
