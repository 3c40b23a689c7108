#include "io/parquet/chunk_reader.h"

#include <algorithm>
#include <cstring>
#include <optional>
#include <string>
#include <type_traits>
#include <vector>

#include "core/error.h"
#include "io/parquet/budget.h"
#include "io/parquet/compression.h"
#include "io/parquet/delta.h"
#include "io/parquet/plain.h"
#include "io/parquet/rle.h"

namespace fibertune::parquet {
namespace {

using Bytes = std::span<const uint8_t>;

Bytes as_bytes(const std::string& s) { return {reinterpret_cast<const uint8_t*>(s.data()), s.size()}; }

// The levels and non-null values of a whole chunk, before they are assembled into rows.
struct ChunkData {
  std::vector<uint32_t> definition;
  std::vector<uint32_t> repetition;
  Values values;
};

class ChunkDecoder {
 public:
  ChunkDecoder(const ColumnMetaData& meta, const ColumnDescriptor& column, int64_t num_rows, Budget& budget)
      : meta_(meta), column_(column), num_rows_(num_rows), budget_(budget), chunk_where_(budget.where()) {
    data_.values = empty_values(column.type);
  }

  ChunkData decode(Bytes chunk) {
    check(meta_.num_values >= 0, "column chunk declares ", meta_.num_values, " values");
    size_t pos = 0;
    int64_t seen = 0;
    while (seen < meta_.num_values) {
      check(pos < chunk.size(), "column chunk ends after ", seen, " of ", meta_.num_values, " values");
      page_offset_ = pos;
      budget_.at(detail::concat(chunk_where_, ": page at chunk offset ", pos));
      size_t header_size = 0;
      PageHeader header;
      try {
        header = decode_page_header(chunk.subspan(pos), header_size);
      } catch (const Error& e) {
        fail("page at chunk offset ", pos, ": ", e.what());
      }
      pos += header_size;
      const auto size = static_cast<size_t>(header.compressed_page_size);
      check(size <= chunk.size() - pos, "page at chunk offset ", page_offset_, " has ", size,
            " bytes, past the end of the ", chunk.size(), "-byte column chunk");
      const Bytes body = chunk.subspan(pos, size);
      pos += size;
      try {
        switch (header.type) {
          case PageType::kDictionaryPage: read_dictionary(header, body); break;
          case PageType::kDataPage: seen += read_data_page_v1(header, body, seen); break;
          case PageType::kDataPageV2: seen += read_data_page_v2(header, body, seen); break;
          default: break;  // index pages carry nothing we need
        }
      } catch (const OverBudget&) {
        throw;
      } catch (const Error& e) {
        fail("page at chunk offset ", page_offset_, ": ", e.what());
      }
    }
    budget_.at(chunk_where_);
    return std::move(data_);
  }

 private:
  // A compressed page's declared size is charged before decompress() may allocate it. An
  // uncompressed page is a copy of bytes the file holds, so it costs at most the file's size.
  std::string decompress_body(Bytes body, int64_t uncompressed_size) {
    if (meta_.codec != Codec::kUncompressed) {
      budget_.take(static_cast<uint64_t>(uncompressed_size),
                   detail::concat("decompressing a ", to_string(meta_.codec), " page to its declared ",
                                  uncompressed_size, " bytes"));
    }
    return decompress(meta_.codec, body, static_cast<size_t>(uncompressed_size));
  }

  void read_dictionary(const PageHeader& header, Bytes body) {
    const DictionaryPageHeader& d = *header.dictionary_page;
    check(d.encoding == Encoding::kPlain || d.encoding == Encoding::kPlainDictionary, "dictionary page encoding ",
          to_string(d.encoding), " is not supported");
    check(d.num_values >= 0, "dictionary page declares ", d.num_values, " values");
    const std::string bytes = decompress_body(body, header.uncompressed_page_size);
    dictionary_ = empty_values(column_.type);
    decode_plain(as_bytes(bytes), column_.type, column_.type_length, static_cast<size_t>(d.num_values), *dictionary_,
                 budget_);
  }

  // A data page's value count, checked against what its column chunk and row group have left
  // (`seen` values came before it) before anything is sized by it.
  void check_page_values(int32_t num_values, int64_t seen) const {
    check(num_values >= 0, "page declares ", num_values, " values");
    const int64_t left = meta_.num_values - seen;
    check(num_values <= left, "page declares ", num_values, " values, more than the ", left,
          " left in the column chunk");
    // A flat column has one value (or null) per row; a list column's rows show only in its levels.
    check(column_.is_list() || seen + num_values <= num_rows_, "page declares ", num_values,
          " values, so its column chunk holds ", seen + num_values, " values for ", num_rows_, " rows");
  }

  // Levels in data pages v1 are prefixed by their byte length. ref: Encodings.md, RLE
  size_t read_prefixed_levels(Bytes bytes, int16_t max_level, size_t count, std::vector<uint32_t>& out,
                              const char* what) {
    check(bytes.size() >= 4, what, " levels lack their length prefix");
    uint32_t length = 0;
    std::memcpy(&length, bytes.data(), 4);
    check(length <= bytes.size() - 4, what, " levels of ", length, " bytes run past the end of the page");
    decode_levels(bytes.subspan(4, length), max_level, count, out, what);
    return 4 + static_cast<size_t>(length);
  }

  void decode_levels(Bytes bytes, int16_t max_level, size_t count, std::vector<uint32_t>& out, const char* what) {
    budget_.take(count, sizeof(uint32_t), detail::concat("decoding ", what, " levels"));
    const size_t start = out.size();
    decode_rle_hybrid(bytes, bit_width_for(static_cast<uint64_t>(max_level)), count, out);
    for (size_t i = start; i < out.size(); ++i) {
      check(out[i] <= static_cast<uint32_t>(max_level), what, " level ", out[i], " exceeds the maximum ", max_level);
    }
  }

  int64_t read_data_page_v1(const PageHeader& header, Bytes body, int64_t seen) {
    const DataPageHeader& d = *header.data_page;
    check_page_values(d.num_values, seen);
    const std::string page = decompress_body(body, header.uncompressed_page_size);
    Bytes rest = as_bytes(page);
    const auto count = static_cast<size_t>(d.num_values);
    if (column_.max_repetition_level > 0) {
      check(d.repetition_level_encoding == Encoding::kRle, "repetition level encoding ",
            to_string(d.repetition_level_encoding), " is not supported");
      rest =
          rest.subspan(read_prefixed_levels(rest, column_.max_repetition_level, count, data_.repetition, "repetition"));
    }
    if (column_.max_definition_level > 0) {
      check(d.definition_level_encoding == Encoding::kRle, "definition level encoding ",
            to_string(d.definition_level_encoding), " is not supported");
      rest =
          rest.subspan(read_prefixed_levels(rest, column_.max_definition_level, count, data_.definition, "definition"));
    }
    read_values(d.encoding, rest, present_count(count));
    return d.num_values;
  }

  int64_t read_data_page_v2(const PageHeader& header, Bytes body, int64_t seen) {
    const DataPageHeaderV2& d = *header.data_page_v2;
    check_page_values(d.num_values, seen);
    const auto count = static_cast<size_t>(d.num_values);
    // ref: DataPageHeaderV2: levels come first, uncompressed and without length prefixes.
    const int64_t rep_length = d.repetition_levels_byte_length;
    const int64_t def_length = d.definition_levels_byte_length;
    check(rep_length >= 0 && def_length >= 0 && rep_length + def_length <= static_cast<int64_t>(body.size()),
          "level lengths ", rep_length, " + ", def_length, " do not fit the ", body.size(), "-byte page");
    if (column_.max_repetition_level > 0) {
      decode_levels(body.subspan(0, static_cast<size_t>(rep_length)), column_.max_repetition_level, count,
                    data_.repetition, "repetition");
    }
    if (column_.max_definition_level > 0) {
      decode_levels(body.subspan(static_cast<size_t>(rep_length), static_cast<size_t>(def_length)),
                    column_.max_definition_level, count, data_.definition, "definition");
    }
    const Bytes values = body.subspan(static_cast<size_t>(rep_length + def_length));
    const int64_t uncompressed = header.uncompressed_page_size - rep_length - def_length;
    check(uncompressed >= 0, "uncompressed page size ", header.uncompressed_page_size, " is smaller than its levels");
    if (d.is_compressed && meta_.codec != Codec::kUncompressed) {
      const std::string page = decompress_body(values, uncompressed);
      read_values(d.encoding, as_bytes(page), present_count(count));
    } else {
      read_values(d.encoding, values, present_count(count));
    }
    return d.num_values;
  }

  // The number of non-null values among the last `count` definition levels.
  size_t present_count(size_t count) const {
    if (column_.max_definition_level == 0) return count;
    size_t present = 0;
    const auto max = static_cast<uint32_t>(column_.max_definition_level);
    for (size_t i = data_.definition.size() - count; i < data_.definition.size(); ++i)
      present += data_.definition[i] == max;
    return present;
  }

  void read_values(Encoding encoding, Bytes bytes, size_t count) {
    switch (encoding) {
      case Encoding::kPlain:
        decode_plain(bytes, column_.type, column_.type_length, count, data_.values, budget_);
        return;
      case Encoding::kPlainDictionary:
      case Encoding::kRleDictionary: read_dictionary_indices(bytes, count); return;
      case Encoding::kRle:
        // ref: Encodings.md: RLE booleans carry a 4-byte length prefix, then bit width 1.
        if (column_.type == PhysicalType::kBoolean) {
          std::vector<uint32_t> bits;
          check(bytes.size() >= 4, "RLE boolean values lack their length prefix");
          uint32_t length = 0;
          std::memcpy(&length, bytes.data(), 4);
          check(length <= bytes.size() - 4, "RLE boolean values of ", length, " bytes run past the end of the page");
          budget_.take(count, sizeof(uint32_t) + 1, "decoding RLE booleans");
          decode_rle_hybrid(bytes.subspan(4, length), 1, count, bits);
          auto& out = std::get<std::vector<uint8_t>>(data_.values);
          for (const uint32_t b : bits) out.push_back(static_cast<uint8_t>(b & 1));
          return;
        }
        break;
      case Encoding::kDeltaBinaryPacked:
        if (column_.type == PhysicalType::kInt32 || column_.type == PhysicalType::kInt64) {
          // Decoded at 64 bits, then copied into the column's own width.
          const size_t width = column_.type == PhysicalType::kInt64 ? sizeof(int64_t) : sizeof(int32_t);
          budget_.take(count, sizeof(int64_t) + width, "decoding DELTA_BINARY_PACKED values");
          std::vector<int64_t> decoded;
          decode_delta_binary_packed(bytes, count, decoded);
          if (column_.type == PhysicalType::kInt64) {
            auto& out = std::get<std::vector<int64_t>>(data_.values);
            out.insert(out.end(), decoded.begin(), decoded.end());
          } else {
            auto& out = std::get<std::vector<int32_t>>(data_.values);
            for (const int64_t v : decoded) out.push_back(static_cast<int32_t>(v));
          }
          return;
        }
        break;
      case Encoding::kDeltaLengthByteArray:
        if (column_.type == PhysicalType::kByteArray) {
          decode_delta_length_byte_array(bytes, count, std::get<std::vector<std::string>>(data_.values), budget_);
          return;
        }
        break;
      case Encoding::kDeltaByteArray:
        if (column_.type == PhysicalType::kByteArray) {
          decode_delta_byte_array(bytes, count, std::get<std::vector<std::string>>(data_.values), budget_);
          return;
        }
        break;
      default: break;
    }
    fail("value encoding ", to_string(encoding), " is not supported for ", to_string(column_.type));
  }

  void read_dictionary_indices(Bytes bytes, size_t count) {
    check(dictionary_.has_value(), "dictionary-encoded page without a dictionary page before it");
    if (count == 0) return;
    check(!bytes.empty(), "dictionary indices lack their bit width");
    // ref: Encodings.md, "Dictionary Encoding": one byte of bit width, then the RLE hybrid.
    budget_.take(count, sizeof(uint32_t), "decoding dictionary indices");
    std::vector<uint32_t> indices;
    decode_rle_hybrid(bytes.subspan(1), bytes[0], count, indices);
    std::visit(
        [&](auto& out) {
          using Vector = std::decay_t<decltype(out)>;
          const Vector& dict = std::get<Vector>(*dictionary_);
          charge_lookups(dict, indices);
          for (const uint32_t index : indices) out.push_back(dict[index]);
        },
        data_.values);
  }

  // Checks the indices and charges the copies they are about to make: each value, and for
  // strings its text, which is how a few bytes of RLE repeat one long entry a billion times.
  template <typename T>
  void charge_lookups(const std::vector<T>& dict, const std::vector<uint32_t>& indices) {
    uint64_t text = 0;
    for (const uint32_t index : indices) {
      check(index < dict.size(), "dictionary index ", index, " is out of range (", dict.size(), " entries)");
      if constexpr (std::is_same_v<T, std::string>) text += dict[index].size();
    }
    budget_.take(indices.size() * sizeof(T) + text, "copying dictionary values");  // at most 2^31 x 2^31 + 2^36
  }

  const ColumnMetaData& meta_;
  const ColumnDescriptor& column_;
  int64_t num_rows_;
  Budget& budget_;
  std::string chunk_where_;  // the budget's place for the whole chunk; each page adds its offset
  ChunkData data_;
  std::optional<Values> dictionary_;
  size_t page_offset_ = 0;
};

// Charges what assemble() appends: per slot a value and a validity byte, per list row an offset
// and a validity byte. Null slots are why: a run of nulls is a few bytes of levels, but each
// null is a whole default value in the column.
template <typename T>
void charge_slots(const ChunkData& data, const ColumnDescriptor& column, size_t levels, Budget& budget) {
  budget.take(levels, sizeof(T) + 1, "assembling values");
  if (column.is_list()) {
    const auto rows = static_cast<uint64_t>(std::count(data.repetition.begin(), data.repetition.end(), 0u));
    budget.take(rows, sizeof(int64_t) + 1, "assembling list rows");
  }
}

// Scatters the non-null values over the slots given by the levels, appending rows to `out`. The
// values are moved out of `data`.
template <typename T>
void assemble(ChunkData& data, const ColumnDescriptor& column, int64_t num_rows, Budget& budget, Column& out) {
  auto& dense = std::get<std::vector<T>>(data.values);
  auto& values = std::get<std::vector<T>>(out.values);
  const auto max_def = static_cast<uint32_t>(column.max_definition_level);
  const size_t levels = column.max_definition_level > 0 ? data.definition.size() : dense.size();
  charge_slots<T>(data, column, levels, budget);
  const int64_t rows_before = out.num_rows;
  size_t next = 0;
  // Masks stay empty until the first null, then cover every slot; `slots` counts the new one.
  auto push_mask = [](std::vector<uint8_t>& mask, size_t slots, bool valid) {
    if (valid) {
      if (!mask.empty()) mask.push_back(1);
      return;
    }
    if (mask.empty()) mask.assign(slots - 1, 1);
    mask.push_back(0);
  };
  auto take_value = [&](size_t i, std::vector<uint8_t>& mask) {
    const bool valid = column.max_definition_level == 0 || data.definition[i] == max_def;
    if (valid) {
      check(next < dense.size(), "definition levels call for more values than the pages hold (", dense.size(), ")");
      values.push_back(std::move(dense[next++]));
    } else {
      values.push_back(T{});
    }
    push_mask(mask, values.size(), valid);
  };
  if (!column.is_list()) {
    check(static_cast<int64_t>(levels) == num_rows, "column chunk holds ", levels, " values for ", num_rows, " rows");
    for (size_t i = 0; i < levels; ++i) take_value(i, out.validity);
    out.num_rows += num_rows;
  } else {
    check(column.max_repetition_level == 1, "nested lists (repetition level ", column.max_repetition_level,
          ") are not supported");
    check(data.repetition.size() == levels, "column chunk has ", data.repetition.size(), " repetition levels and ",
          levels, " definition levels");
    const auto element_def = static_cast<uint32_t>(column.repeated_definition_level);
    for (size_t i = 0; i < levels; ++i) {
      const uint32_t def = column.max_definition_level > 0 ? data.definition[i] : max_def;
      if (data.repetition[i] == 0) {
        if (out.num_rows > rows_before) out.offsets.push_back(static_cast<int64_t>(values.size()));
        ++out.num_rows;
        // ref: below the repeated node's level minus one, an ancestor of the list is null.
        push_mask(out.validity, static_cast<size_t>(out.num_rows), def + 1 >= element_def);
      } else {
        check(out.num_rows > rows_before, "column chunk starts with repetition level ", data.repetition[i]);
      }
      if (def >= element_def) take_value(i, out.element_validity);
    }
    if (out.num_rows > rows_before) out.offsets.push_back(static_cast<int64_t>(values.size()));
    check(out.num_rows - rows_before == num_rows, "column chunk holds ", out.num_rows - rows_before, " rows, not ",
          num_rows);
  }
  check(next == dense.size(), "page values (", dense.size(), ") do not match the definition levels (", next,
        " non-null)");
}

}  // namespace

void read_column_chunk(std::span<const uint8_t> chunk, const ColumnMetaData& meta, const ColumnDescriptor& column,
                       int64_t num_rows, Budget& budget, Column& out) {
  ChunkData data = ChunkDecoder(meta, column, num_rows, budget).decode(chunk);
  std::visit(
      [&](const auto& v) {
        assemble<typename std::decay_t<decltype(v)>::value_type>(data, column, num_rows, budget, out);
      },
      data.values);
}

}  // namespace fibertune::parquet
