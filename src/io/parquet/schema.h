// The leaf columns of a Parquet schema, with the names users see and the levels the decoder
// needs. ref: parquet-format README "Nested Encoding", LogicalTypes.md "Lists"
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "io/parquet/metadata.h"
#include "io/parquet/types.h"

namespace fibertune::parquet {

enum class LogicalKind {
  kNone,     // a plain physical type (BYTE_ARRAY without annotation is binary)
  kString,   // BYTE_ARRAY annotated STRING / UTF8
  kInteger,  // INT32/INT64 annotated INTEGER / INT_n / UINT_n; see ColumnDescriptor::integer
  kOther,    // another annotation (DATE, TIMESTAMP, DECIMAL, ...); values are the physical ones
};

struct ColumnDescriptor {
  // Field names joined by '.', with the internal nodes of a LIST ("list"/"element", "array",
  // "bag"/"array_element") left out: "observation.state", "observation.image.bytes".
  std::string path;
  // Every schema node name from the root's child down to the leaf, as ColumnMetaData's
  // path_in_schema spells it.
  std::vector<std::string> schema_path;
  PhysicalType type = PhysicalType::kBoolean;
  int32_t type_length = 0;  // FIXED_LEN_BYTE_ARRAY width
  LogicalKind logical = LogicalKind::kNone;
  IntAnnotation integer;  // when logical == kInteger
  int16_t max_definition_level = 0;
  int16_t max_repetition_level = 0;
  // The definition level of the repeated node: a list element exists when a value's definition
  // level reaches it, the list is empty at one below, and null further down.
  int16_t repeated_definition_level = 0;

  bool is_list() const { return max_repetition_level > 0; }
};

class Budget;

// The leaves of `elements` (the flattened, depth-first schema of FileMetaData) in file order,
// charging `budget` (when given: the schema comes from a file) for their names first.
// Throws fibertune::Error (without a file name) when the tree is malformed: children beyond the
// list, negative counts, a leaf without a physical type, nesting deeper than
// limits().parquet_max_schema_depth, or elements left over after the root's subtree; OverBudget
// (io/parquet/budget.h) when the budget runs out.
std::vector<ColumnDescriptor> build_schema(const std::vector<SchemaElement>& elements, Budget* budget = nullptr);

}  // namespace fibertune::parquet
