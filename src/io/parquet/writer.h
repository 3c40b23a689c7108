// Writes Parquet files that pyarrow, arrow-rs and hyparquet read: PLAIN values, RLE levels,
// data pages v1, min/max statistics for numeric columns, one row group per write_row_group call.
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "core/atomic_file.h"
#include "io/parquet/column.h"
#include "io/parquet/compression.h"
#include "io/parquet/metadata.h"
#include "io/parquet/schema.h"

namespace fibertune::parquet {

// What a column (or a list's elements) holds. STRING is BYTE_ARRAY annotated UTF8; BINARY is
// plain BYTE_ARRAY. Both take std::vector<std::string> values; BOOLEAN takes uint8_t 0/1.
enum class ValueType { kBoolean, kInt32, kInt64, kFloat, kDouble, kString, kBinary };

// Builds the schema of a file to write, one top-level field at a time.
class SchemaBuilder {
 public:
  // A flat column; optional columns may hold nulls (Column::validity).
  SchemaBuilder& column(std::string name, ValueType type, bool optional = false);
  // A list column in the three-level form pyarrow writes: `name` (LIST) { repeated list {
  // element } }. `optional`: rows may be null; `element_optional`: elements may be null.
  SchemaBuilder& list(std::string name, ValueType element, bool optional = false, bool element_optional = false);
  // A struct {bytes: binary, path: string}, as Hugging Face datasets store images. It gives two
  // leaf columns, "<name>.bytes" and "<name>.path", both optional; the struct itself is never null.
  SchemaBuilder& image(std::string name);

  // The flattened schema (root first), as it goes into the footer.
  std::vector<SchemaElement> elements() const;

 private:
  std::vector<SchemaElement> fields_;  // without the root
  int32_t top_level_ = 0;
};

struct WriterOptions {
  // SNAPPY when this build has libsnappy, else UNCOMPRESSED. ZSTD and GZIP work where available.
  Codec compression = default_codec();
  // Rows per data page; a column chunk is split into pages on row boundaries.
  int64_t rows_per_page = 20000;
  std::vector<KeyValue> key_value_metadata;
  std::string created_by = "fibertune parquet writer";
};

// Writes a file through a temporary beside `path`, renamed over `path` by close(): until then,
// and if anything fails, `path` is untouched (the temporary is removed).
class Writer {
 public:
  // Creates the temporary file. Throws fibertune::Error naming `path` when it cannot be created,
  // the schema is empty, or options.compression is unavailable in this build.
  Writer(std::filesystem::path path, const SchemaBuilder& schema, WriterOptions options = {});
  ~Writer();
  Writer(const Writer&) = delete;
  Writer& operator=(const Writer&) = delete;

  // Leaf columns in the order write_row_group expects them.
  const std::vector<ColumnDescriptor>& columns() const { return columns_; }

  // Appends one row group: one Column per leaf column, all with the same num_rows (for flat
  // columns values.size(); for lists offsets.size() - 1). Throws fibertune::Error naming the file
  // and column for a wrong number of columns, a value type that does not match the schema,
  // offsets that are not increasing from 0 to values.size(), masks of the wrong size, nulls in a
  // required column, or a write failure.
  void write_row_group(std::span<const Column> columns);

  // Writes the footer, flushes the file to disk and renames it to `path`. Throws
  // fibertune::Error naming the file on failure (the temporary is then removed).
  void close();

 private:
  void write_bytes(std::string_view bytes);
  ColumnChunk write_chunk(const Column& column, const ColumnDescriptor& descriptor, int64_t rows, size_t group);
  void discard();

  std::filesystem::path path_;
  std::unique_ptr<AtomicFile> temporary_;  // the file being written, renamed at close()
  WriterOptions options_;
  FileMetaData metadata_;
  std::vector<ColumnDescriptor> columns_;
  int fd_ = -1;
  int64_t offset_ = 0;
};

}  // namespace fibertune::parquet
