// Decodes the pages of one column chunk and appends its rows to a Column.
#pragma once

#include <cstdint>
#include <span>

#include "io/parquet/column.h"
#include "io/parquet/metadata.h"
#include "io/parquet/schema.h"

namespace fibertune::parquet {

// Appends the `num_rows` rows stored in `chunk` (the bytes of one column chunk: an optional
// dictionary page, then data pages v1/v2) to `out`, which must start with
// values = empty_values(column.type) and, for a list column, offsets = {0}.
// `level_budget` is decremented by the number of levels decoded; a chunk that would take it below
// zero is rejected, so that a few bytes cannot declare billions of values.
// Throws fibertune::Error (message without file/column; the reader adds them) naming the page
// offset within the chunk for: page headers that are malformed or run past the chunk, unknown
// encodings or codecs, level or value counts that disagree, dictionary indices out of range, or
// a row count different from `num_rows`.
void read_column_chunk(std::span<const uint8_t> chunk, const ColumnMetaData& meta,
                       const ColumnDescriptor& column, int64_t num_rows, int64_t& level_budget,
                       Column& out);

}  // namespace fibertune::parquet
