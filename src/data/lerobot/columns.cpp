#include "data/lerobot/columns.h"

#include <cstring>

#include "core/error.h"
#include "core/shape_text.h"
#include "io/parquet/types.h"

namespace fibertune {
namespace {

using parquet::PhysicalType;
using parquet::ValueType;

PhysicalType physical_of(ValueType t) {
  switch (t) {
    case ValueType::kBoolean: return PhysicalType::kBoolean;
    case ValueType::kInt32: return PhysicalType::kInt32;
    case ValueType::kInt64: return PhysicalType::kInt64;
    case ValueType::kFloat: return PhysicalType::kFloat;
    case ValueType::kDouble: return PhysicalType::kDouble;
    default: return PhysicalType::kByteArray;
  }
}

// Copies a decoded value vector into a [n] tensor of `out_type`.
template <typename T>
torch::Tensor to_tensor(const std::vector<T>& v, torch::ScalarType source, torch::ScalarType out_type) {
  auto t = torch::empty({static_cast<int64_t>(v.size())}, torch::TensorOptions().dtype(source));
  if (!v.empty()) std::memcpy(t.data_ptr(), v.data(), v.size() * sizeof(T));
  return t.to(out_type);
}

}  // namespace

torch::ScalarType feature_scalar_type(FeatureType type) {
  switch (type) {
    case FeatureType::kFloat32: return torch::kFloat;
    case FeatureType::kFloat64: return torch::kDouble;
    case FeatureType::kInt64: return torch::kLong;
    case FeatureType::kInt32: return torch::kInt;
    case FeatureType::kInt16: return torch::kShort;
    case FeatureType::kInt8: return torch::kChar;
    case FeatureType::kUInt8: return torch::kByte;
    case FeatureType::kBool: return torch::kBool;
    case FeatureType::kImage:
    case FeatureType::kVideo: return torch::kByte;
    case FeatureType::kString: break;
  }
  fail("feature dtype 'string' has no tensor type");
}

bool is_numeric_feature(const FeatureSpec& f) { return !f.is_visual() && f.type != FeatureType::kString; }

ColumnLayout column_layout(const FeatureSpec& f) {
  check(is_numeric_feature(f), "feature '", f.key, "': dtype ", feature_type_name(f.type),
        " is not stored as a numeric parquet column");
  check(f.shape.size() <= 1, "feature '", f.key, "': shape ", shape_text(f.shape),
        " has more than one dimension, which LeRobot stores as nested arrays (not supported)");
  ColumnLayout layout;
  switch (f.type) {
    case FeatureType::kFloat32: layout.type = ValueType::kFloat; break;
    case FeatureType::kFloat64: layout.type = ValueType::kDouble; break;
    case FeatureType::kInt64: layout.type = ValueType::kInt64; break;
    // Narrow integers travel as INT32: what Parquet stores them as (pyarrow adds an INT(8|16)
    // annotation; readers that load with LeRobot's declared features cast back).
    case FeatureType::kInt32:
    case FeatureType::kInt16:
    case FeatureType::kInt8:
    case FeatureType::kUInt8: layout.type = ValueType::kInt32; break;
    case FeatureType::kBool: layout.type = ValueType::kBoolean; break;
    default: break;
  }
  layout.width = f.shape.empty() ? 1 : f.shape[0];
  layout.list = !f.shape.empty() && f.shape[0] != 1;
  return layout;
}

parquet::Column column_from_tensor(const torch::Tensor& values, const FeatureSpec& f) {
  const auto layout = column_layout(f);
  const int64_t n = values.size(0);
  const auto flat = values.reshape({n * layout.width}).contiguous();
  parquet::Column c;
  c.num_rows = n;
  if (layout.list) {
    c.offsets.resize(static_cast<size_t>(n) + 1);
    for (int64_t r = 0; r <= n; ++r) c.offsets[static_cast<size_t>(r)] = r * layout.width;
  }
  auto copy = [&](auto tag, torch::ScalarType st) {
    using T = decltype(tag);
    const auto t = flat.to(st).contiguous();
    std::vector<T> v(static_cast<size_t>(t.numel()));
    if (!v.empty()) std::memcpy(v.data(), t.data_ptr(), v.size() * sizeof(T));
    c.values = std::move(v);
  };
  switch (layout.type) {
    case ValueType::kFloat: copy(float{}, torch::kFloat); break;
    case ValueType::kDouble: copy(double{}, torch::kDouble); break;
    case ValueType::kInt64: copy(int64_t{}, torch::kLong); break;
    case ValueType::kInt32: copy(int32_t{}, torch::kInt); break;
    case ValueType::kBoolean: copy(uint8_t{}, torch::kByte); break;
    default: fail("feature '", f.key, "': unsupported column type");
  }
  return c;
}

void check_column_schema(const parquet::ColumnDescriptor& d, const FeatureSpec& f, const std::string& file) {
  const auto layout = column_layout(f);
  const auto want = physical_of(layout.type);
  // float64 features may come as FLOAT and vice versa in no LeRobot writer: be exact.
  check(d.type == want, file, ": column '", f.key, "' is ", parquet::to_string(d.type), " but info.json declares ",
        feature_type_name(f.type), " (", parquet::to_string(want), ")");
  if (layout.list)
    check(d.is_list(), file, ": column '", f.key, "' is a flat column but info.json declares shape ",
          shape_text(f.shape), " (a list of ", layout.width, ")");
  check(d.max_repetition_level <= 1, file, ": column '", f.key, "' is a nested list; info.json declares shape ",
        shape_text(f.shape));
}

torch::Tensor tensor_from_column(const parquet::Column& column, const parquet::ColumnDescriptor& d,
                                 const FeatureSpec& f, const std::string& file) {
  check_column_schema(d, f, file);
  const auto layout = column_layout(f);
  const int64_t n = column.num_rows;
  for (int64_t r = 0; r < n; ++r) check(!column.is_null(r), file, ": column '", f.key, "' is null at row ", r);
  if (d.is_list()) {
    // A shape-[1] feature may also come as a list of one (some writers keep every vector a list).
    check(column.element_validity.empty() || std::find(column.element_validity.begin(), column.element_validity.end(),
                                                       0) == column.element_validity.end(),
          file, ": column '", f.key, "' has null elements");
    for (int64_t r = 0; r < n; ++r) {
      const int64_t len = column.offsets[static_cast<size_t>(r) + 1] - column.offsets[static_cast<size_t>(r)];
      check(len == layout.width, file, ": column '", f.key, "' row ", r, " has ", len,
            " values but info.json declares shape ", shape_text(f.shape));
    }
  }
  const auto out_type = feature_scalar_type(f.type);
  torch::Tensor flat;
  std::visit(
      [&](const auto& v) {
        using T = typename std::decay_t<decltype(v)>::value_type;
        if constexpr (std::is_same_v<T, float>)
          flat = to_tensor(v, torch::kFloat, out_type);
        else if constexpr (std::is_same_v<T, double>)
          flat = to_tensor(v, torch::kDouble, out_type);
        else if constexpr (std::is_same_v<T, int64_t>)
          flat = to_tensor(v, torch::kLong, out_type);
        else if constexpr (std::is_same_v<T, int32_t>)
          flat = to_tensor(v, torch::kInt, out_type);
        else if constexpr (std::is_same_v<T, uint8_t>)
          flat = to_tensor(v, torch::kByte, out_type);
        else
          fail(file, ": column '", f.key, "' holds byte arrays, expected numbers");
      },
      column.values);
  check(flat.numel() == n * layout.width, file, ": column '", f.key, "' has ", flat.numel(), " values for ", n,
        " rows, expected ", n * layout.width);
  std::vector<int64_t> shape = {n};
  shape.insert(shape.end(), f.shape.begin(), f.shape.end());
  return flat.reshape(shape);
}

}  // namespace fibertune
