// How LeRobot features map to Parquet columns, both ways, with the schema checks the reader
// makes. ref: lerobot datasets/utils.py get_hf_features_from_features: a feature of shape [1]
// is a flat Value column, a feature of shape [D] a (fixed-size) list of D values.
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <string>

#include "data/lerobot/info.h"
#include "io/parquet/column.h"
#include "io/parquet/schema.h"
#include "io/parquet/writer.h"

namespace fibertune {

struct ColumnLayout {
  parquet::ValueType type = parquet::ValueType::kFloat;
  bool list = false;  // shape [D], D != 1: a LIST column of `width` values per row
  int64_t width = 1;  // values per row
};

// The storage of non-visual feature `f`. Throws fibertune::Error naming the feature for the
// dtypes and shapes this code does not store: string, image, video, int16/int8/uint8 (written
// by pyarrow with integer annotations our writer lacks) and shapes of more than one dimension.
ColumnLayout column_layout(const FeatureSpec& f);

// The LibTorch dtype of a feature's values (float32 -> kFloat, ...).
torch::ScalarType feature_scalar_type(FeatureType type);

// Whether the feature is numeric and stored in the data files (not a string, image or video).
bool is_numeric_feature(const FeatureSpec& f);

// The Parquet column of `values` [N, *f.shape] (or [N] for shape [1] / []), contiguous, of the
// feature's dtype.
parquet::Column column_from_tensor(const torch::Tensor& values, const FeatureSpec& f);

// Decodes column `f.key` of `reader` into [N, *f.shape] in the feature's dtype, checking the
// physical type, list-ness, list lengths and nulls against the schema; every mismatch is one
// error naming `file`, the column, and what was expected and found (and the row where one
// applies).
torch::Tensor tensor_from_column(const parquet::Column& column, const parquet::ColumnDescriptor& descriptor,
                                 const FeatureSpec& f, const std::string& file);

// Checks the leaf `descriptor` against feature `f` without reading values: physical type and
// list-ness. Throws naming `file` and the column.
void check_column_schema(const parquet::ColumnDescriptor& descriptor, const FeatureSpec& f, const std::string& file);

}  // namespace fibertune
