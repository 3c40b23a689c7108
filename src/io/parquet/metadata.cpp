#include "io/parquet/metadata.h"

#include "core/error.h"
#include "core/limits.h"
#include "io/parquet/budget.h"
#include "io/parquet/thrift_compact.h"

namespace fibertune::parquet {
namespace {

using thrift::Decoder;
using thrift::Encoder;
using thrift::FieldHeader;

// Calls on_field(header) for each field of the struct that starts at the decoder's position.
template <typename OnField>
void read_struct(Decoder& in, OnField&& on_field) {
  in.begin_struct();
  for (FieldHeader f = in.next_field(); f.type != thrift::kStop; f = in.next_field()) on_field(f);
  in.end_struct();
}

// Calls read_element() once per element of a list field of `element_type`.
template <typename ReadElement>
void read_list(Decoder& in, const FieldHeader& f, uint8_t element_type, ReadElement&& read_element) {
  const thrift::ListHeader list = in.read_list(f, element_type);
  for (uint32_t i = 0; i < list.size; ++i) read_element();
}

// Decodes a list of structs into `out`, charging their decoded size first: an empty struct takes
// one byte of footer but a ColumnChunk, say, is a few hundred bytes in memory. A null budget is
// for footers we trust (tests decode the ones our writer made).
template <typename T, typename DecodeOne>
void read_structs(Decoder& in, const thrift::ListHeader& list, Budget* budget, const char* what, std::vector<T>& out,
                  DecodeOne&& decode_one) {
  if (budget != nullptr) budget->take(list.size, sizeof(T), what);
  for (uint32_t i = 0; i < list.size; ++i) out.push_back(decode_one(in));
}

void require(bool seen, const char* structure, const char* field) {
  check(seen, "thrift: ", structure, " lacks required field ", field);
}

Statistics decode_statistics(Decoder& in) {
  Statistics s;
  std::optional<std::string> legacy_min, legacy_max;
  read_struct(in, [&](const FieldHeader& f) {
    switch (f.id) {
      case 1: legacy_max = in.read_binary(f); break;
      case 2: legacy_min = in.read_binary(f); break;
      case 3: s.null_count = in.read_i64(f); break;
      case 5: s.max = in.read_binary(f); break;
      case 6: s.min = in.read_binary(f); break;
      default: in.skip(f.type);
    }
  });
  if (!s.min && !s.max) {
    s.min = std::move(legacy_min);
    s.max = std::move(legacy_max);
  }
  return s;
}

LogicalTypeInfo decode_logical_type(Decoder& in) {
  LogicalTypeInfo info;
  read_struct(in, [&](const FieldHeader& f) {
    info.kind = f.id;
    if (f.id == 10 && f.type == thrift::kStruct) {
      read_struct(in, [&](const FieldHeader& g) {
        if (g.id == 1 && g.type == thrift::kByte) {
          info.integer.bit_width = in.read_byte(g);
        } else if (g.id == 2 && (g.type == thrift::kTrue || g.type == thrift::kFalse)) {
          info.integer.is_signed = in.read_bool(g);
        } else {
          in.skip(g.type);
        }
      });
    } else {
      in.skip(f.type);
    }
  });
  return info;
}

SchemaElement decode_schema_element(Decoder& in) {
  SchemaElement e;
  bool has_name = false;
  read_struct(in, [&](const FieldHeader& f) {
    switch (f.id) {
      case 1: e.type = static_cast<PhysicalType>(in.read_i32(f)); break;
      case 2: e.type_length = in.read_i32(f); break;
      case 3: e.repetition = static_cast<Repetition>(in.read_i32(f)); break;
      case 4:
        e.name = in.read_binary(f);
        has_name = true;
        break;
      case 5: e.num_children = in.read_i32(f); break;
      case 6: e.converted_type = static_cast<ConvertedType>(in.read_i32(f)); break;
      case 10:
        if (f.type == thrift::kStruct)
          e.logical_type = decode_logical_type(in);
        else
          in.skip(f.type);
        break;
      default: in.skip(f.type);
    }
  });
  require(has_name, "SchemaElement", "name");
  return e;
}

ColumnMetaData decode_column_metadata(Decoder& in) {
  ColumnMetaData m;
  bool has_type = false, has_codec = false, has_values = false, has_size = false, has_offset = false;
  read_struct(in, [&](const FieldHeader& f) {
    switch (f.id) {
      case 1:
        m.type = static_cast<PhysicalType>(in.read_i32(f));
        has_type = true;
        break;
      case 2:
        read_list(in, f, thrift::kI32, [&] { m.encodings.push_back(static_cast<Encoding>(in.read_i32_element())); });
        break;
      case 3: read_list(in, f, thrift::kBinary, [&] { m.path_in_schema.push_back(in.read_binary_element()); }); break;
      case 4:
        m.codec = static_cast<Codec>(in.read_i32(f));
        has_codec = true;
        break;
      case 5:
        m.num_values = in.read_i64(f);
        has_values = true;
        break;
      case 6: m.total_uncompressed_size = in.read_i64(f); break;
      case 7:
        m.total_compressed_size = in.read_i64(f);
        has_size = true;
        break;
      case 9:
        m.data_page_offset = in.read_i64(f);
        has_offset = true;
        break;
      case 11: m.dictionary_page_offset = in.read_i64(f); break;
      case 12:
        if (f.type == thrift::kStruct)
          m.statistics = decode_statistics(in);
        else
          in.skip(f.type);
        break;
      default: in.skip(f.type);
    }
  });
  require(has_type, "ColumnMetaData", "type");
  require(has_codec, "ColumnMetaData", "codec");
  require(has_values, "ColumnMetaData", "num_values");
  require(has_size, "ColumnMetaData", "total_compressed_size");
  require(has_offset, "ColumnMetaData", "data_page_offset");
  return m;
}

ColumnChunk decode_column_chunk(Decoder& in) {
  ColumnChunk c;
  read_struct(in, [&](const FieldHeader& f) {
    switch (f.id) {
      case 2: c.file_offset = in.read_i64(f); break;
      case 3:
        if (f.type == thrift::kStruct)
          c.meta_data = decode_column_metadata(in);
        else
          in.skip(f.type);
        break;
      default: in.skip(f.type);
    }
  });
  return c;
}

RowGroup decode_row_group(Decoder& in, Budget* budget) {
  RowGroup g;
  bool has_rows = false;
  read_struct(in, [&](const FieldHeader& f) {
    switch (f.id) {
      case 1:
        read_structs(in, in.read_list(f, thrift::kStruct), budget, "decoding column chunks", g.columns,
                     decode_column_chunk);
        break;
      case 2: g.total_byte_size = in.read_i64(f); break;
      case 3:
        g.num_rows = in.read_i64(f);
        has_rows = true;
        break;
      default: in.skip(f.type);
    }
  });
  require(has_rows, "RowGroup", "num_rows");
  return g;
}

KeyValue decode_key_value(Decoder& in) {
  KeyValue kv;
  read_struct(in, [&](const FieldHeader& f) {
    switch (f.id) {
      case 1: kv.key = in.read_binary(f); break;
      case 2: kv.value = in.read_binary(f); break;
      default: in.skip(f.type);
    }
  });
  return kv;
}

// The schema's element list, whose length is checked against the limit before any is decoded.
void read_schema(Decoder& in, const FieldHeader& f, Budget* budget, std::vector<SchemaElement>& out) {
  const thrift::ListHeader list = in.read_list(f, thrift::kStruct);
  const uint64_t max = limits().parquet_max_schema_elements;
  check(list.size <= max, "schema declares ", list.size, " elements, more than the ", max, " allowed",
        limit_hint("parquet_max_schema_elements"));
  read_structs(in, list, budget, "decoding schema elements", out, decode_schema_element);
}

}  // namespace

FileMetaData decode_file_metadata(std::span<const uint8_t> bytes, Budget* budget) {
  Decoder in(bytes);
  FileMetaData m;
  bool has_schema = false, has_rows = false;
  read_struct(in, [&](const FieldHeader& f) {
    switch (f.id) {
      case 1: m.version = in.read_i32(f); break;
      case 2:
        read_schema(in, f, budget, m.schema);
        has_schema = true;
        break;
      case 3:
        m.num_rows = in.read_i64(f);
        has_rows = true;
        break;
      case 4:
        read_structs(in, in.read_list(f, thrift::kStruct), budget, "decoding row groups", m.row_groups,
                     [&](Decoder& d) { return decode_row_group(d, budget); });
        break;
      case 5:
        read_structs(in, in.read_list(f, thrift::kStruct), budget, "decoding key-value metadata", m.key_value_metadata,
                     decode_key_value);
        break;
      case 6: m.created_by = in.read_binary(f); break;
      default: in.skip(f.type);
    }
  });
  require(has_schema, "FileMetaData", "schema");
  require(has_rows, "FileMetaData", "num_rows");
  return m;
}

PageHeader decode_page_header(std::span<const uint8_t> bytes, size_t& header_size) {
  Decoder in(bytes);
  PageHeader h;
  bool has_type = false, has_sizes = false;
  read_struct(in, [&](const FieldHeader& f) {
    switch (f.id) {
      case 1:
        h.type = static_cast<PageType>(in.read_i32(f));
        has_type = true;
        break;
      case 2: h.uncompressed_page_size = in.read_i32(f); break;
      case 3:
        h.compressed_page_size = in.read_i32(f);
        has_sizes = true;
        break;
      case 5:
        if (f.type != thrift::kStruct) {
          in.skip(f.type);
          break;
        }
        h.data_page.emplace();
        read_struct(in, [&](const FieldHeader& g) {
          switch (g.id) {
            case 1: h.data_page->num_values = in.read_i32(g); break;
            case 2: h.data_page->encoding = static_cast<Encoding>(in.read_i32(g)); break;
            case 3: h.data_page->definition_level_encoding = static_cast<Encoding>(in.read_i32(g)); break;
            case 4: h.data_page->repetition_level_encoding = static_cast<Encoding>(in.read_i32(g)); break;
            default: in.skip(g.type);
          }
        });
        break;
      case 7:
        if (f.type != thrift::kStruct) {
          in.skip(f.type);
          break;
        }
        h.dictionary_page.emplace();
        read_struct(in, [&](const FieldHeader& g) {
          switch (g.id) {
            case 1: h.dictionary_page->num_values = in.read_i32(g); break;
            case 2: h.dictionary_page->encoding = static_cast<Encoding>(in.read_i32(g)); break;
            default: in.skip(g.type);
          }
        });
        break;
      case 8:
        if (f.type != thrift::kStruct) {
          in.skip(f.type);
          break;
        }
        h.data_page_v2.emplace();
        read_struct(in, [&](const FieldHeader& g) {
          auto& v2 = *h.data_page_v2;
          switch (g.id) {
            case 1: v2.num_values = in.read_i32(g); break;
            case 2: v2.num_nulls = in.read_i32(g); break;
            case 3: v2.num_rows = in.read_i32(g); break;
            case 4: v2.encoding = static_cast<Encoding>(in.read_i32(g)); break;
            case 5: v2.definition_levels_byte_length = in.read_i32(g); break;
            case 6: v2.repetition_levels_byte_length = in.read_i32(g); break;
            case 7: v2.is_compressed = in.read_bool(g); break;
            default: in.skip(g.type);
          }
        });
        break;
      default: in.skip(f.type);
    }
  });
  require(has_type, "PageHeader", "type");
  require(has_sizes, "PageHeader", "compressed_page_size");
  check(h.compressed_page_size >= 0 && h.uncompressed_page_size >= 0, "page header has negative sizes (",
        h.compressed_page_size, " compressed, ", h.uncompressed_page_size, " uncompressed)");
  if (h.type == PageType::kDataPage) check(h.data_page.has_value(), "DATA_PAGE without data_page_header");
  if (h.type == PageType::kDataPageV2) check(h.data_page_v2.has_value(), "DATA_PAGE_V2 without data_page_header_v2");
  if (h.type == PageType::kDictionaryPage) {
    check(h.dictionary_page.has_value(), "DICTIONARY_PAGE without dictionary_page_header");
  }
  header_size = in.position();
  return h;
}

namespace {

void encode_statistics(Encoder& out, int16_t id, const Statistics& s) {
  out.field_struct(id);
  if (s.null_count) out.field_i64(3, *s.null_count);
  if (s.max) out.field_binary(5, *s.max);
  if (s.min) out.field_binary(6, *s.min);
  out.end_struct();
}

void encode_schema_element(Encoder& out, const SchemaElement& e) {
  out.begin_struct();
  if (e.type) out.field_i32(1, static_cast<int32_t>(*e.type));
  if (e.type_length != 0) out.field_i32(2, e.type_length);
  if (e.repetition) out.field_i32(3, static_cast<int32_t>(*e.repetition));
  out.field_binary(4, e.name);
  if (e.num_children != 0) out.field_i32(5, e.num_children);
  if (e.converted_type != ConvertedType::kNone) out.field_i32(6, static_cast<int32_t>(e.converted_type));
  if (e.logical_type.kind != 0) {
    // Only annotations without parameters (STRING, LIST) are written; INTEGER is implied by the
    // physical type for the widths we write.
    out.field_struct(10);
    out.field_struct(e.logical_type.kind);
    out.end_struct();
    out.end_struct();
  }
  out.end_struct();
}

void encode_column_chunk(Encoder& out, const ColumnChunk& c) {
  out.begin_struct();
  out.field_i64(2, c.file_offset);
  if (c.meta_data) {
    const ColumnMetaData& m = *c.meta_data;
    out.field_struct(3);
    out.field_i32(1, static_cast<int32_t>(m.type));
    out.field_list(2, thrift::kI32, static_cast<uint32_t>(m.encodings.size()));
    for (const Encoding e : m.encodings) out.element_i32(static_cast<int32_t>(e));
    out.field_list(3, thrift::kBinary, static_cast<uint32_t>(m.path_in_schema.size()));
    for (const std::string& name : m.path_in_schema) out.element_binary(name);
    out.field_i32(4, static_cast<int32_t>(m.codec));
    out.field_i64(5, m.num_values);
    out.field_i64(6, m.total_uncompressed_size);
    out.field_i64(7, m.total_compressed_size);
    out.field_i64(9, m.data_page_offset);
    if (m.dictionary_page_offset) out.field_i64(11, *m.dictionary_page_offset);
    if (m.statistics) encode_statistics(out, 12, *m.statistics);
    out.end_struct();
  }
  out.end_struct();
}

}  // namespace

std::string encode_file_metadata(const FileMetaData& m) {
  Encoder out;
  out.begin_struct();
  out.field_i32(1, m.version);
  out.field_list(2, thrift::kStruct, static_cast<uint32_t>(m.schema.size()));
  uint32_t leaves = 0;
  for (const SchemaElement& e : m.schema) {
    encode_schema_element(out, e);
    if (e.num_children == 0 && &e != &m.schema.front()) ++leaves;
  }
  out.field_i64(3, m.num_rows);
  out.field_list(4, thrift::kStruct, static_cast<uint32_t>(m.row_groups.size()));
  for (const RowGroup& g : m.row_groups) {
    out.begin_struct();
    out.field_list(1, thrift::kStruct, static_cast<uint32_t>(g.columns.size()));
    for (const ColumnChunk& c : g.columns) encode_column_chunk(out, c);
    out.field_i64(2, g.total_byte_size);
    out.field_i64(3, g.num_rows);
    out.end_struct();
  }
  if (!m.key_value_metadata.empty()) {
    out.field_list(5, thrift::kStruct, static_cast<uint32_t>(m.key_value_metadata.size()));
    for (const KeyValue& kv : m.key_value_metadata) {
      out.begin_struct();
      out.field_binary(1, kv.key);
      if (kv.value) out.field_binary(2, *kv.value);
      out.end_struct();
    }
  }
  if (m.created_by) out.field_binary(6, *m.created_by);
  // TYPE_ORDER for every leaf tells readers that min_value/max_value use the type's natural
  // order. ref: parquet.thrift, ColumnOrder
  out.field_list(7, thrift::kStruct, leaves);
  for (uint32_t i = 0; i < leaves; ++i) {
    out.begin_struct();
    out.field_struct(1);
    out.end_struct();
    out.end_struct();
  }
  out.end_struct();
  return out.bytes();
}

std::string encode_page_header(const PageHeader& h) {
  Encoder out;
  out.begin_struct();
  out.field_i32(1, static_cast<int32_t>(h.type));
  out.field_i32(2, h.uncompressed_page_size);
  out.field_i32(3, h.compressed_page_size);
  if (h.data_page) {
    out.field_struct(5);
    out.field_i32(1, h.data_page->num_values);
    out.field_i32(2, static_cast<int32_t>(h.data_page->encoding));
    out.field_i32(3, static_cast<int32_t>(h.data_page->definition_level_encoding));
    out.field_i32(4, static_cast<int32_t>(h.data_page->repetition_level_encoding));
    out.end_struct();
  }
  if (h.dictionary_page) {
    out.field_struct(7);
    out.field_i32(1, h.dictionary_page->num_values);
    out.field_i32(2, static_cast<int32_t>(h.dictionary_page->encoding));
    out.end_struct();
  }
  if (h.data_page_v2) {
    const DataPageHeaderV2& v2 = *h.data_page_v2;
    out.field_struct(8);
    out.field_i32(1, v2.num_values);
    out.field_i32(2, v2.num_nulls);
    out.field_i32(3, v2.num_rows);
    out.field_i32(4, static_cast<int32_t>(v2.encoding));
    out.field_i32(5, v2.definition_levels_byte_length);
    out.field_i32(6, v2.repetition_levels_byte_length);
    out.field_bool(7, v2.is_compressed);
    out.end_struct();
  }
  out.end_struct();
  return out.bytes();
}

}  // namespace fibertune::parquet
