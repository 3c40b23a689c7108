#include "io/parquet/reader.h"

#include <cstring>
#include <mutex>

#include "core/error.h"
#include "core/mapped_file.h"
#include "io/parquet/budget.h"
#include "io/parquet/chunk_reader.h"
#include "io/parquet/plain.h"

namespace fibertune::parquet {

// The file's decode budget, shared by copies of the reader. read_column holds `mutex` while it
// decodes, so that the budget is charged by one column at a time.
struct Reader::Decoding {
  Decoding(const std::string& file, uint64_t file_bytes) : budget(file, file_bytes) {}
  std::mutex mutex;
  Budget budget;
};

namespace {

constexpr size_t kMagicSize = 4;
constexpr char kMagic[] = "PAR1";

std::optional<int64_t> decode_int_stat(const std::optional<std::string>& bytes, PhysicalType type) {
  if (!bytes) return std::nullopt;
  if (type == PhysicalType::kInt64 && bytes->size() == 8) {
    int64_t v = 0;
    std::memcpy(&v, bytes->data(), 8);
    return v;
  }
  if (type == PhysicalType::kInt32 && bytes->size() == 4) {
    int32_t v = 0;
    std::memcpy(&v, bytes->data(), 4);
    return v;
  }
  return std::nullopt;
}

}  // namespace

Reader Reader::open(const std::filesystem::path& path) {
  const std::string name = path.string();
  std::shared_ptr<const MappedFile> mapping;
  try {
    mapping = std::make_shared<const MappedFile>(path);
  } catch (const Error& e) {
    fail("parquet: ", e.what());
  }
  const auto bytes = mapping->bytes();
  check(bytes.size() >= 2 * kMagicSize + 4, "parquet: ", name, ": file of ", bytes.size(),
        " bytes is too short to be parquet (at least 12)");
  const std::span<const uint8_t> view(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size());
  return Reader(std::move(mapping), view, name);
}

Reader Reader::from_buffer(std::string bytes, std::string name) {
  auto owner = std::make_shared<std::string>(std::move(bytes));
  const std::span<const uint8_t> span(reinterpret_cast<const uint8_t*>(owner->data()), owner->size());
  return Reader(std::move(owner), span, std::move(name));
}

Reader::Reader(std::shared_ptr<const void> owner, std::span<const uint8_t> bytes, std::string name)
    : owner_(std::move(owner)),
      bytes_(bytes),
      name_(std::move(name)),
      decoding_(std::make_shared<Decoding>(name_, bytes_.size())) {
  // ref: File Format: "PAR1" <column chunks> <footer> <4-byte footer length> "PAR1"
  const size_t size = bytes_.size();
  check(size >= 2 * kMagicSize + 4, "parquet: ", name_, ": file of ", size,
        " bytes is too short to be parquet (at least 12)");
  check(std::memcmp(bytes_.data(), kMagic, kMagicSize) == 0, "parquet: ", name_, ": missing PAR1 magic at the start");
  check(std::memcmp(bytes_.data() + size - kMagicSize, kMagic, kMagicSize) == 0, "parquet: ", name_,
        ": missing PAR1 magic at the end (truncated or not parquet)");
  uint32_t footer_length = 0;
  std::memcpy(&footer_length, bytes_.data() + size - kMagicSize - 4, 4);
  check(footer_length <= size - 2 * kMagicSize - 4, "parquet: ", name_, ": footer length ", footer_length,
        " exceeds the ", size, "-byte file");
  const size_t footer_start = size - kMagicSize - 4 - footer_length;
  Budget& budget = decoding_->budget;
  budget.at("footer");
  try {
    metadata_ = decode_file_metadata(bytes_.subspan(footer_start, footer_length), &budget);
    columns_ = build_schema(metadata_.schema, &budget);
  } catch (const OverBudget&) {
    throw;
  } catch (const Error& e) {
    fail("parquet: ", name_, ": footer: ", e.what());
  }
  check(metadata_.num_rows >= 0, "parquet: ", name_, ": footer declares ", metadata_.num_rows, " rows");
  int64_t rows = 0;
  for (size_t g = 0; g < metadata_.row_groups.size(); ++g) {
    const RowGroup& group = metadata_.row_groups[g];
    check(group.columns.size() == columns_.size(), "parquet: ", name_, ": row group ", g, " has ", group.columns.size(),
          " column chunks for ", columns_.size(), " schema columns");
    check(group.num_rows >= 0 && group.num_rows <= metadata_.num_rows - rows, "parquet: ", name_, ": row group ", g,
          " declares ", group.num_rows, " rows, beyond the file's ", metadata_.num_rows);
    rows += group.num_rows;
    RowGroupInfo info;
    info.num_rows = group.num_rows;
    budget.take(group.columns.size(), sizeof(ColumnChunkInfo), "listing column chunks");
    for (size_t c = 0; c < group.columns.size(); ++c) {
      const auto& meta = group.columns[c].meta_data;
      check(meta.has_value(), "parquet: ", name_, ": column '", columns_[c].path, "' row group ", g,
            " has no metadata (external column chunks are not supported)");
      check(meta->path_in_schema == columns_[c].schema_path, "parquet: ", name_, ": column chunk ", c, " of row group ",
            g, " does not match schema column '", columns_[c].path, "'");
      check(meta->type == columns_[c].type, "parquet: ", name_, ": column '", columns_[c].path, "' row group ", g,
            " has type ", to_string(meta->type), ", the schema says ", to_string(columns_[c].type));
      info.columns.push_back({meta->codec, meta->num_values, meta->total_compressed_size, meta->statistics});
    }
    row_groups_.push_back(std::move(info));
  }
  check(rows == metadata_.num_rows, "parquet: ", name_, ": row groups hold ", rows, " rows, the footer says ",
        metadata_.num_rows);
}

bool Reader::has_column(std::string_view path) const {
  for (const ColumnDescriptor& c : columns_) {
    if (c.path == path) return true;
  }
  return false;
}

size_t Reader::column_index(std::string_view path) const {
  for (size_t i = 0; i < columns_.size(); ++i) {
    if (columns_[i].path == path) return i;
  }
  fail("parquet: ", name_, ": no column '", path, "' (", columns_.size(), " leaf columns)");
}

const ColumnDescriptor& Reader::column(std::string_view path) const { return columns_[column_index(path)]; }

Column Reader::read_column(std::string_view path) const {
  std::vector<size_t> all(row_groups_.size());
  for (size_t i = 0; i < all.size(); ++i) all[i] = i;
  return read_column(path, all);
}

Column Reader::read_column(std::string_view path, std::span<const size_t> row_groups) const {
  const size_t index = column_index(path);
  const ColumnDescriptor& column = columns_[index];
  Column out;
  try {
    out.values = empty_values(column.type);
  } catch (const Error& e) {
    fail("parquet: ", name_, ": column '", column.path, "': ", e.what());
  }
  if (column.is_list()) out.offsets.push_back(0);
  const std::lock_guard lock(decoding_->mutex);
  Budget& budget = decoding_->budget;
  for (const size_t g : row_groups) {
    check(g < row_groups_.size(), "parquet: ", name_, ": column '", column.path, "': no row group ", g, " (",
          row_groups_.size(), " row groups)");
    const ColumnMetaData& meta = *metadata_.row_groups[g].columns[index].meta_data;
    // The chunk starts at its dictionary page when it has one. ref: ColumnMetaData
    int64_t start = meta.data_page_offset;
    if (meta.dictionary_page_offset && *meta.dictionary_page_offset > 0 && *meta.dictionary_page_offset < start) {
      start = *meta.dictionary_page_offset;
    }
    const auto file_size = static_cast<int64_t>(bytes_.size());
    check(start >= static_cast<int64_t>(kMagicSize) && meta.total_compressed_size >= 0 && start <= file_size &&
              meta.total_compressed_size <= file_size - start,
          "parquet: ", name_, ": column '", column.path, "' row group ", g, ": chunk at offset ", start, " of ",
          meta.total_compressed_size, " bytes lies outside the ", file_size, "-byte file");
    budget.at(detail::concat("column '", column.path, "' row group ", g));
    try {
      read_column_chunk(bytes_.subspan(static_cast<size_t>(start), static_cast<size_t>(meta.total_compressed_size)),
                        meta, column, row_groups_[g].num_rows, budget, out);
    } catch (const OverBudget&) {
      throw;
    } catch (const Error& e) {
      fail("parquet: ", name_, ": column '", column.path, "' row group ", g, ": ", e.what());
    }
  }
  return out;
}

std::vector<size_t> Reader::row_groups_overlapping(std::string_view path, int64_t lo, int64_t hi) const {
  const size_t index = column_index(path);
  const ColumnDescriptor& column = columns_[index];
  check(column.type == PhysicalType::kInt32 || column.type == PhysicalType::kInt64, "parquet: ", name_, ": column '",
        column.path, "' is ", to_string(column.type), ", row group selection needs INT32 or INT64");
  std::vector<size_t> selected;
  for (size_t g = 0; g < row_groups_.size(); ++g) {
    const auto& stats = row_groups_[g].columns[index].statistics;
    const auto min = stats ? decode_int_stat(stats->min, column.type) : std::nullopt;
    const auto max = stats ? decode_int_stat(stats->max, column.type) : std::nullopt;
    if ((min && *min > hi) || (max && *max < lo)) continue;
    selected.push_back(g);
  }
  return selected;
}

}  // namespace fibertune::parquet
