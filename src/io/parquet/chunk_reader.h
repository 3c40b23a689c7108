// Decodes the pages of one column chunk and appends its rows to a Column.
#pragma once

#include <cstdint>
#include <span>

#include "io/parquet/column.h"
#include "io/parquet/metadata.h"
#include "io/parquet/schema.h"

namespace fibertune::parquet {

class Budget;

// Appends the `num_rows` rows stored in `chunk` (the bytes of one column chunk: an optional
// dictionary page, then data pages v1/v2) to `out`, which must start with
// values = empty_values(column.type) and, for a list column, offsets = {0}.
// Everything decoded is charged to `budget` before it is allocated: decompressed pages, levels,
// dictionary indices, values and the rows they are assembled into. The budget's place should
// name the chunk ("column 'x' row group 0"); each page adds its offset to it.
// Throws OverBudget when the budget runs out, with a complete message. Throws fibertune::Error
// (message without file/column; the reader adds them) naming the page offset within the chunk
// for: page headers that are malformed or run past the chunk, unknown encodings or codecs, a page
// declaring more values than its column chunk has left (or, in a flat column, than its row group
// has rows), level or value counts that disagree, dictionary indices out of range, or a row count
// different from `num_rows`.
void read_column_chunk(std::span<const uint8_t> chunk, const ColumnMetaData& meta, const ColumnDescriptor& column,
                       int64_t num_rows, Budget& budget, Column& out);

}  // namespace fibertune::parquet
