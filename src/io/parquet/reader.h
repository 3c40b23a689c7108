// Reads Parquet files: the schema, row-group statistics and whole columns, decoded.
//
// Supported: physical types BOOLEAN, INT32, INT64, FLOAT, DOUBLE, BYTE_ARRAY,
// FIXED_LEN_BYTE_ARRAY; flat columns under any nesting of optional/required structs (dotted
// paths such as "image.bytes") and one level of LIST; encodings PLAIN, RLE_DICTIONARY /
// PLAIN_DICTIONARY, RLE (levels, booleans), DELTA_BINARY_PACKED (INT32/INT64),
// DELTA_LENGTH_BYTE_ARRAY / DELTA_BYTE_ARRAY (BYTE_ARRAY); data pages v1 and
// v2; codecs UNCOMPRESSED, SNAPPY, ZSTD, GZIP (each where its library was found at build time).
//
// Every error is a fibertune::Error whose one-line message starts with "parquet: <file>:" and
// names the column, row group and page where it applies. Nothing reads out of bounds on
// malformed input.
//
// Files may come from strangers, so what one makes us allocate is bounded: everything decoded
// from it over the reader's life (footer, schema, each column read) is charged, before it is
// allocated, to one DecodeBudget (core/limits.h) of max(decode_floor_bytes, decode_max_ratio x
// file size). Reading a column twice charges it twice. The schema is also bounded by
// parquet_max_schema_elements and parquet_max_schema_depth.
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "io/parquet/column.h"
#include "io/parquet/metadata.h"
#include "io/parquet/schema.h"

namespace fibertune::parquet {

struct ColumnChunkInfo {
  Codec codec = Codec::kUncompressed;
  int64_t num_values = 0;  // levels, including nulls and list elements
  int64_t compressed_size = 0;
  std::optional<Statistics> statistics;  // min/max are PLAIN-encoded single values
};

struct RowGroupInfo {
  int64_t num_rows = 0;
  std::vector<ColumnChunkInfo> columns;  // in schema() order
};

class Reader {
 public:
  // Memory-maps `path` and decodes its footer. Throws fibertune::Error when the file cannot be
  // opened, is shorter than 12 bytes, lacks the "PAR1" magic at either end, declares a footer
  // length beyond the file, has a malformed footer, a schema beyond the limits or over the
  // budget, or its row groups disagree with the schema.
  static Reader open(const std::filesystem::path& path);

  // The same over bytes already in memory (kept alive by the reader); `name` stands for the file
  // in error messages.
  static Reader from_buffer(std::string bytes, std::string name);

  // Leaf columns in file order.
  const std::vector<ColumnDescriptor>& schema() const { return columns_; }
  // The leaf named `path` (ColumnDescriptor::path); throws fibertune::Error naming the file and
  // the missing column.
  const ColumnDescriptor& column(std::string_view path) const;
  bool has_column(std::string_view path) const;

  int64_t num_rows() const { return metadata_.num_rows; }
  const std::vector<RowGroupInfo>& row_groups() const { return row_groups_; }
  const std::vector<KeyValue>& key_value_metadata() const { return metadata_.key_value_metadata; }
  const std::string& name() const { return name_; }

  // Decodes column `path` over all row groups, or over `row_groups` (indices, in the given order).
  // Only that column's chunks are read. Throws fibertune::Error naming the file, column, row group
  // and page offset for an unknown column or row group index, a chunk outside the file, an
  // unavailable codec, an unsupported encoding, malformed data, or a column that would take the
  // file past its decode budget. Calls on one reader (or its copies) run one at a time.
  Column read_column(std::string_view path) const;
  Column read_column(std::string_view path, std::span<const size_t> row_groups) const;

  // The row groups whose statistics for INT32/INT64 column `path` overlap [lo, hi] (inclusive);
  // row groups without statistics are kept, since they may overlap. Use it to read only the rows
  // of some episodes: read_column(path, row_groups_overlapping("episode_index", 3, 5)).
  std::vector<size_t> row_groups_overlapping(std::string_view path, int64_t lo, int64_t hi) const;

 private:
  struct Decoding;

  Reader(std::shared_ptr<const void> owner, std::span<const uint8_t> bytes, std::string name);
  size_t column_index(std::string_view path) const;

  std::shared_ptr<const void> owner_;  // keeps the mapping or the buffer alive
  std::span<const uint8_t> bytes_;
  std::string name_;
  FileMetaData metadata_;
  std::vector<ColumnDescriptor> columns_;
  std::vector<RowGroupInfo> row_groups_;
  std::shared_ptr<Decoding> decoding_;  // the decode budget; declared after name_ and bytes_, which size it
};

}  // namespace fibertune::parquet
