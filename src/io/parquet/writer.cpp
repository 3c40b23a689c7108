#include "io/parquet/writer.h"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <limits>
#include <type_traits>

#include "core/atomic_file.h"
#include "core/error.h"
#include "io/parquet/plain.h"
#include "io/parquet/rle.h"

namespace fibertune::parquet {
namespace {

constexpr char kMagic[] = "PAR1";

SchemaElement leaf(std::string name, ValueType type, Repetition repetition) {
  SchemaElement e;
  e.name = std::move(name);
  e.repetition = repetition;
  switch (type) {
    case ValueType::kBoolean: e.type = PhysicalType::kBoolean; break;
    case ValueType::kInt32: e.type = PhysicalType::kInt32; break;
    case ValueType::kInt64: e.type = PhysicalType::kInt64; break;
    case ValueType::kFloat: e.type = PhysicalType::kFloat; break;
    case ValueType::kDouble: e.type = PhysicalType::kDouble; break;
    case ValueType::kString:
      e.type = PhysicalType::kByteArray;
      e.converted_type = ConvertedType::kUtf8;
      e.logical_type.kind = 1;  // ref: LogicalType STRING
      break;
    case ValueType::kBinary: e.type = PhysicalType::kByteArray; break;
  }
  return e;
}

SchemaElement group(std::string name, Repetition repetition, int32_t children) {
  SchemaElement e;
  e.name = std::move(name);
  e.repetition = repetition;
  e.num_children = children;
  return e;
}

Repetition optional_if(bool optional) { return optional ? Repetition::kOptional : Repetition::kRequired; }

// Widens [min, max] by the present values in [begin, end) of a numeric column.
template <typename T>
void accumulate_stats(const std::vector<T>& v, size_t begin, size_t end, std::span<const uint8_t> mask,
                      std::optional<T>& min, std::optional<T>& max) {
  for (size_t i = begin; i < end; ++i) {
    if (!mask.empty() && mask[i] == 0) continue;
    if constexpr (std::is_floating_point_v<T>) {
      if (std::isnan(v[i])) continue;  // ref: NaN must not be written into min/max
    }
    if (!min || v[i] < *min) min = v[i];
    if (!max || v[i] > *max) max = v[i];
  }
}

template <typename T>
std::string plain_bytes(T value) {
  return {reinterpret_cast<const char*>(&value), sizeof(T)};
}

}  // namespace

SchemaBuilder& SchemaBuilder::column(std::string name, ValueType type, bool optional) {
  fields_.push_back(leaf(std::move(name), type, optional_if(optional)));
  ++top_level_;
  return *this;
}

SchemaBuilder& SchemaBuilder::list(std::string name, ValueType element, bool optional, bool element_optional) {
  SchemaElement outer = group(std::move(name), optional_if(optional), 1);
  outer.converted_type = ConvertedType::kList;
  outer.logical_type.kind = 3;  // ref: LogicalType LIST
  fields_.push_back(std::move(outer));
  fields_.push_back(group("list", Repetition::kRepeated, 1));
  fields_.push_back(leaf("element", element, optional_if(element_optional)));
  ++top_level_;
  return *this;
}

SchemaBuilder& SchemaBuilder::image(std::string name) {
  fields_.push_back(group(std::move(name), Repetition::kOptional, 2));
  fields_.push_back(leaf("bytes", ValueType::kBinary, Repetition::kOptional));
  fields_.push_back(leaf("path", ValueType::kString, Repetition::kOptional));
  ++top_level_;
  return *this;
}

std::vector<SchemaElement> SchemaBuilder::elements() const {
  std::vector<SchemaElement> all;
  all.push_back(group("schema", Repetition::kRequired, top_level_));
  all.front().repetition.reset();  // ref: the root has no repetition
  all.insert(all.end(), fields_.begin(), fields_.end());
  return all;
}

Writer::Writer(std::filesystem::path path, const SchemaBuilder& schema, WriterOptions options)
    : path_(std::move(path)), options_(std::move(options)) {
  metadata_.version = 1;
  metadata_.schema = schema.elements();
  metadata_.key_value_metadata = options_.key_value_metadata;
  metadata_.created_by = options_.created_by;
  columns_ = build_schema(metadata_.schema);
  check(!columns_.empty(), "parquet: ", path_.string(), ": the schema has no columns");
  check(codec_available(options_.compression), "parquet: ", path_.string(), ": codec ", to_string(options_.compression),
        " is unavailable in this build");
  check(options_.rows_per_page > 0, "parquet: ", path_.string(), ": rows_per_page must be positive");
  temporary_ = std::make_unique<AtomicFile>(path_);
  fd_ = ::open(temporary_->path().c_str(), O_CREAT | O_WRONLY | O_TRUNC | O_CLOEXEC, 0644);
  check(fd_ >= 0, "parquet: ", path_.string(), ": cannot create ", temporary_->path().string(), ": ",
        std::strerror(errno));
  try {
    write_bytes({kMagic, 4});
  } catch (...) {
    discard();
    throw;
  }
}

Writer::~Writer() {
  if (fd_ >= 0) discard();
}

void Writer::discard() {
  ::close(fd_);
  fd_ = -1;
  temporary_.reset();  // removes the temporary file
}

void Writer::write_bytes(std::string_view bytes) {
  size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t n = ::write(fd_, bytes.data() + done, bytes.size() - done);
    if (n < 0 && errno == EINTR) continue;
    check(n > 0, "parquet: ", path_.string(), ": write failed: ", std::strerror(errno));
    done += static_cast<size_t>(n);
  }
  offset_ += static_cast<int64_t>(bytes.size());
}

void Writer::write_row_group(std::span<const Column> columns) {
  check(fd_ >= 0, "parquet: ", path_.string(), ": write_row_group after close");
  check(columns.size() == columns_.size(), "parquet: ", path_.string(), ": row group has ", columns.size(),
        " columns, the schema has ", columns_.size());
  const int64_t rows = columns.empty() ? 0 : columns[0].num_rows;
  RowGroup group;
  group.num_rows = rows;
  try {
    for (size_t c = 0; c < columns.size(); ++c) {
      group.columns.push_back(write_chunk(columns[c], columns_[c], rows, metadata_.row_groups.size()));
      group.total_byte_size += group.columns.back().meta_data->total_uncompressed_size;
    }
  } catch (...) {
    discard();
    throw;
  }
  metadata_.num_rows += rows;
  metadata_.row_groups.push_back(std::move(group));
}

namespace {

// A column's values, validity and offsets against its descriptor and the group's row count.
void check_column(const Column& column, const ColumnDescriptor& d, int64_t rows, const std::string& where) {
  check(column.values.index() == empty_values(d.type).index(), where, "values have the wrong type for ",
        to_string(d.type));
  check(column.num_rows == rows, where, column.num_rows, " rows, the first column has ", rows);
  const size_t count = value_count(column.values);
  const auto num_rows = static_cast<size_t>(rows);
  check(column.validity.empty() || column.validity.size() == num_rows, where, "validity has ", column.validity.size(),
        " entries for ", rows, " rows");
  if (d.is_list()) {
    check(column.offsets.size() == num_rows + 1 && column.offsets.front() == 0 &&
              column.offsets.back() == static_cast<int64_t>(count),
          where, "offsets must run from 0 to ", count, " over ", rows + 1, " entries");
    for (size_t r = 0; r < num_rows; ++r) {
      check(column.offsets[r] <= column.offsets[r + 1], where, "offsets decrease at row ", r);
    }
    check(column.element_validity.empty() || column.element_validity.size() == count, where, "element_validity has ",
          column.element_validity.size(), " entries for ", count, " values");
  } else {
    check(count == num_rows, where, count, " values for ", rows, " rows");
    check(column.offsets.empty() && column.element_validity.empty(), where, "offsets given for a flat column");
  }
  // A null needs a definition level below the maximum that still means "this node is null".
  const bool nullable_rows = d.is_list() ? d.repeated_definition_level >= 2 : d.max_definition_level > 0;
  const bool nullable_elements = d.is_list() && d.max_definition_level > d.repeated_definition_level;
  for (const uint8_t v : column.validity) check(v != 0 || nullable_rows, where, "null in a required column");
  for (const uint8_t v : column.element_validity)
    check(v != 0 || nullable_elements, where, "null element in a list of required elements");
}

// The repetition and definition levels of rows [first, last), the values they cover and the
// nulls among them.
struct PageLevels {
  std::vector<uint32_t> def, rep;
  size_t begin = 0, end = 0;
  int64_t nulls = 0;
};

PageLevels page_levels(const Column& column, const ColumnDescriptor& d, size_t first, size_t last,
                       std::span<const uint8_t> mask, const std::string& where) {
  PageLevels p;
  p.begin = first;
  p.end = last;
  const auto max_def = static_cast<uint32_t>(d.max_definition_level);
  if (d.is_list()) {
    p.begin = static_cast<size_t>(column.offsets[first]);
    p.end = static_cast<size_t>(column.offsets[last]);
    const auto element_def = static_cast<uint32_t>(d.repeated_definition_level);
    for (size_t r = first; r < last; ++r) {
      const auto b = static_cast<size_t>(column.offsets[r]), e = static_cast<size_t>(column.offsets[r + 1]);
      if (column.is_null(static_cast<int64_t>(r))) {
        check(b == e, where, "null row ", r, " has list elements");
        p.rep.push_back(0);
        p.def.push_back(element_def - 2);
        ++p.nulls;
        continue;
      }
      if (b == e) {
        p.rep.push_back(0);
        p.def.push_back(element_def - 1);
        continue;
      }
      for (size_t i = b; i < e; ++i) {
        p.rep.push_back(i == b ? 0 : 1);
        const bool present = mask.empty() || mask[i] != 0;
        p.def.push_back(present ? max_def : max_def - 1);
        p.nulls += present ? 0 : 1;
      }
    }
  } else if (d.max_definition_level > 0) {
    for (size_t r = first; r < last; ++r) {
      const bool present = !column.is_null(static_cast<int64_t>(r));
      p.def.push_back(present ? max_def : max_def - 1);
      p.nulls += present ? 0 : 1;
    }
  }
  return p;
}

// ref: data page v1: [repetition levels][definition levels][values], each level block
// prefixed by its 4-byte length.
std::string page_body(const Column& column, const ColumnDescriptor& d, const PageLevels& levels,
                      std::span<const uint8_t> mask) {
  std::string body;
  for (const auto* block : {&levels.rep, &levels.def}) {
    const int16_t max_level = block == &levels.rep ? d.max_repetition_level : d.max_definition_level;
    if (max_level == 0) continue;
    std::string encoded;
    encode_rle_hybrid(*block, bit_width_for(static_cast<uint64_t>(max_level)), encoded);
    const auto length = static_cast<uint32_t>(encoded.size());
    body.append(reinterpret_cast<const char*>(&length), 4);
    body.append(encoded);
  }
  encode_plain(column.values, levels.begin, levels.end, mask, body);
  return body;
}

Statistics column_statistics(const Column& column, std::span<const uint8_t> mask, int64_t nulls) {
  Statistics stats;
  stats.null_count = nulls;
  std::visit(
      [&](const auto& v) {
        using T = typename std::decay_t<decltype(v)>::value_type;
        if constexpr (std::is_arithmetic_v<T> && !std::is_same_v<T, uint8_t>) {
          std::optional<T> min, max;
          accumulate_stats(v, 0, v.size(), mask, min, max);
          if constexpr (std::is_floating_point_v<T>) {
            // ref: parquet.thrift ColumnOrder: a zero min is written -0.0, a zero max +0.0.
            if (min && *min == 0) min = -T{0};
            if (max && *max == 0) max = T{0};
          }
          if (min) stats.min = plain_bytes(*min);
          if (max) stats.max = plain_bytes(*max);
        }
      },
      column.values);
  return stats;
}

}  // namespace

ColumnChunk Writer::write_chunk(const Column& column, const ColumnDescriptor& d, int64_t rows, size_t group_index) {
  const std::string where =
      "parquet: " + path_.string() + ": column '" + d.path + "' row group " + std::to_string(group_index) + ": ";
  check_column(column, d, rows, where);
  const auto num_rows = static_cast<size_t>(rows);
  const std::span<const uint8_t> mask =
      d.is_list() ? std::span<const uint8_t>(column.element_validity) : std::span<const uint8_t>(column.validity);
  ColumnMetaData meta;
  meta.type = d.type;
  meta.encodings = {Encoding::kPlain, Encoding::kRle};
  meta.path_in_schema = d.schema_path;
  meta.codec = options_.compression;
  meta.data_page_offset = offset_;
  int64_t nulls = 0;
  const auto step = static_cast<size_t>(options_.rows_per_page);
  for (size_t first = 0; first < num_rows || (first == 0 && num_rows == 0); first += step) {
    const size_t last = std::min(num_rows, first + step);
    const PageLevels levels = page_levels(column, d, first, last, mask, where);
    nulls += levels.nulls;
    const std::string body = page_body(column, d, levels, mask);
    const std::string compressed = compress(options_.compression, body);
    constexpr size_t kMaxPage = std::numeric_limits<int32_t>::max();
    check(body.size() <= kMaxPage && compressed.size() <= kMaxPage, where, "a page of ", body.size(),
          " bytes exceeds the 2 GiB page limit; use smaller rows_per_page");
    PageHeader header;
    header.type = PageType::kDataPage;
    header.uncompressed_page_size = static_cast<int32_t>(body.size());
    header.compressed_page_size = static_cast<int32_t>(compressed.size());
    const size_t count = d.is_list() ? levels.rep.size() : last - first;
    header.data_page = DataPageHeader{static_cast<int32_t>(count), Encoding::kPlain, Encoding::kRle, Encoding::kRle};
    const std::string header_bytes = encode_page_header(header);
    write_bytes(header_bytes);
    write_bytes(compressed);
    meta.num_values += static_cast<int64_t>(count);
    meta.total_compressed_size += static_cast<int64_t>(header_bytes.size() + compressed.size());
    meta.total_uncompressed_size += static_cast<int64_t>(header_bytes.size() + body.size());
    if (num_rows == 0) break;
  }
  meta.statistics = column_statistics(column, mask, nulls);
  ColumnChunk chunk;
  chunk.file_offset = meta.data_page_offset;
  chunk.meta_data = std::move(meta);
  return chunk;
}

void Writer::close() {
  check(fd_ >= 0, "parquet: ", path_.string(), ": close called twice or after a failed write");
  try {
    const std::string footer = encode_file_metadata(metadata_);
    write_bytes(footer);
    const auto length = static_cast<uint32_t>(footer.size());
    write_bytes({reinterpret_cast<const char*>(&length), 4});
    write_bytes({kMagic, 4});
    check(::close(fd_) == 0, "parquet: ", path_.string(), ": close failed: ", std::strerror(errno));
    fd_ = -1;
    temporary_->commit();  // fsync, then rename over the target
  } catch (...) {
    if (fd_ >= 0) ::close(fd_);
    fd_ = -1;
    temporary_.reset();
    throw;
  }
}

}  // namespace fibertune::parquet
