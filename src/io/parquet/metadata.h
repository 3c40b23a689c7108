// The Parquet metadata structures the reader and writer use, and their Thrift compact
// decoding/encoding. Fields we do not model are skipped on read and not written.
// ref: parquet-format src/main/thrift/parquet.thrift
#pragma once

#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "io/parquet/types.h"

namespace fibertune::parquet {

// Min/max are the PLAIN encoding of one value (little-endian numbers, raw bytes for binary).
// Writers put them in min_value/max_value (fields 5/6); old writers only in min/max (1/2), which
// the decoder falls back to when the new fields are absent.
struct Statistics {
  std::optional<std::string> min;
  std::optional<std::string> max;
  std::optional<int64_t> null_count;
};

struct IntAnnotation {
  int8_t bit_width = 0;
  bool is_signed = true;
};

// LogicalType is a union; we keep which member was set (its field id) and the INTEGER details.
struct LogicalTypeInfo {
  int16_t kind = 0;  // 0: absent; 1 STRING, 3 LIST, 10 INTEGER, ... (the union field id)
  IntAnnotation integer;
};

struct SchemaElement {
  std::optional<PhysicalType> type;
  int32_t type_length = 0;
  std::optional<Repetition> repetition;
  std::string name;
  int32_t num_children = 0;
  ConvertedType converted_type = ConvertedType::kNone;
  LogicalTypeInfo logical_type;
};

struct KeyValue {
  std::string key;
  std::optional<std::string> value;
};

struct ColumnMetaData {
  PhysicalType type = PhysicalType::kBoolean;
  std::vector<Encoding> encodings;
  std::vector<std::string> path_in_schema;
  Codec codec = Codec::kUncompressed;
  int64_t num_values = 0;
  int64_t total_uncompressed_size = 0;
  int64_t total_compressed_size = 0;
  int64_t data_page_offset = 0;
  std::optional<int64_t> dictionary_page_offset;
  std::optional<Statistics> statistics;
};

struct ColumnChunk {
  int64_t file_offset = 0;
  std::optional<ColumnMetaData> meta_data;
};

struct RowGroup {
  std::vector<ColumnChunk> columns;
  int64_t total_byte_size = 0;
  int64_t num_rows = 0;
};

struct FileMetaData {
  int32_t version = 1;
  std::vector<SchemaElement> schema;
  int64_t num_rows = 0;
  std::vector<RowGroup> row_groups;
  std::vector<KeyValue> key_value_metadata;
  std::optional<std::string> created_by;
};

struct DataPageHeader {
  int32_t num_values = 0;
  Encoding encoding = Encoding::kPlain;
  Encoding definition_level_encoding = Encoding::kRle;
  Encoding repetition_level_encoding = Encoding::kRle;
};

struct DataPageHeaderV2 {
  int32_t num_values = 0;
  int32_t num_nulls = 0;
  int32_t num_rows = 0;
  Encoding encoding = Encoding::kPlain;
  int32_t definition_levels_byte_length = 0;
  int32_t repetition_levels_byte_length = 0;
  bool is_compressed = true;
};

struct DictionaryPageHeader {
  int32_t num_values = 0;
  Encoding encoding = Encoding::kPlain;
};

struct PageHeader {
  PageType type = PageType::kDataPage;
  int32_t uncompressed_page_size = 0;
  int32_t compressed_page_size = 0;
  std::optional<DataPageHeader> data_page;
  std::optional<DictionaryPageHeader> dictionary_page;
  std::optional<DataPageHeaderV2> data_page_v2;
};

class Budget;

// Decodes the footer, charging `budget` (when given) for its lists of structs before they are
// decoded. Throws fibertune::Error (without a file name; the caller adds it) on malformed Thrift,
// a missing required field or more schema elements than limits().parquet_max_schema_elements;
// OverBudget (io/parquet/budget.h) when the budget runs out.
FileMetaData decode_file_metadata(std::span<const uint8_t> bytes, Budget* budget = nullptr);

// Decodes one page header at the start of `bytes`; sets `header_size` to the bytes it used.
// Throws fibertune::Error on malformed Thrift, negative sizes or a data page without its header.
PageHeader decode_page_header(std::span<const uint8_t> bytes, size_t& header_size);

std::string encode_file_metadata(const FileMetaData& metadata);
std::string encode_page_header(const PageHeader& header);

}  // namespace fibertune::parquet
