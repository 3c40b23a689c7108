// A LeRobot-like table written by our writer, shared by the round-trip and cross-check tests.
#pragma once

#include <cmath>
#include <filesystem>
#include <string>
#include <vector>

#include "io/parquet/writer.h"

namespace fibertune::parquet::testing {

inline SchemaBuilder lerobot_schema() {
  SchemaBuilder schema;
  schema.list("observation.state", ValueType::kFloat)
      .list("action", ValueType::kDouble, /*optional=*/true, /*element_optional=*/true)
      .column("timestamp", ValueType::kFloat)
      .column("index", ValueType::kInt64)
      .column("episode_index", ValueType::kInt64)
      .column("small", ValueType::kInt32, /*optional=*/true)
      .column("flag", ValueType::kBoolean)
      .column("task", ValueType::kString, /*optional=*/true)
      .list("ids", ValueType::kInt64)
      .image("observation.image");
  return schema;
}

// Row i of the table, for rows [first, first + rows). Lists: state has 6 floats, action is null
// when i % 7 == 3, empty when i % 7 == 4, else i % 3 + 1 doubles with a null when (i+k) % 4 == 0.
inline std::vector<Column> lerobot_columns(int64_t first, int64_t rows) {
  std::vector<Column> c(11);
  for (auto& column : c) column.num_rows = rows;
  std::vector<float> state;
  std::vector<double> action;
  std::vector<float> timestamp;
  std::vector<int64_t> index, episode, ids;
  std::vector<int32_t> small;
  std::vector<uint8_t> flag;
  std::vector<std::string> task, bytes, path;
  c[0].offsets = {0};
  c[1].offsets = {0};
  c[8].offsets = {0};
  for (int64_t i = first; i < first + rows; ++i) {
    for (int j = 0; j < 6; ++j) state.push_back(static_cast<float>(i) + 0.5f * j);
    c[0].offsets.push_back(static_cast<int64_t>(state.size()));
    c[1].validity.push_back(i % 7 == 3 ? 0 : 1);
    if (i % 7 != 3 && i % 7 != 4) {
      for (int64_t k = 0; k < i % 3 + 1; ++k) {
        const bool present = (i + k) % 4 != 0;
        action.push_back(present ? -1.25 * static_cast<double>(i * 10 + k) : 0.0);
        c[1].element_validity.push_back(present ? 1 : 0);
      }
    }
    c[1].offsets.push_back(static_cast<int64_t>(action.size()));
    timestamp.push_back(static_cast<float>(i) / 30.0f);
    index.push_back(i);
    episode.push_back(i / 25);
    small.push_back(static_cast<int32_t>(i % 5 == 1 ? 0 : -i));
    c[5].validity.push_back(i % 5 == 1 ? 0 : 1);
    flag.push_back(i % 3 == 0 ? 1 : 0);
    std::string text;  // built step by step: GCC 12 warns falsely (-Wrestrict) on "a" + b + "c"
    if (i % 6 != 2) {
      text = "pick cube ";
      text += std::to_string(i % 4);
      text += " \xc3\xa9";
    }
    task.push_back(text);
    c[7].validity.push_back(i % 6 == 2 ? 0 : 1);
    for (int64_t k = 0; k < i % 4; ++k) ids.push_back((int64_t{1} << 40) * k - i);
    c[8].offsets.push_back(static_cast<int64_t>(ids.size()));
    bytes.push_back(std::string(static_cast<size_t>(i % 9), static_cast<char>(i & 255)));
    path.push_back("images/frame_" + std::to_string(i) + ".png");
  }
  c[0].values = state;
  c[1].values = action;
  c[2].values = timestamp;
  c[3].values = index;
  c[4].values = episode;
  c[5].values = small;
  c[6].values = flag;
  c[7].values = task;
  c[8].values = ids;
  c[9].values = bytes;
  c[10].values = path;
  return c;
}

// Writes `groups` row groups of `rows_per_group` rows each.
inline void write_lerobot(const std::filesystem::path& file, WriterOptions options, int groups,
                          int64_t rows_per_group) {
  Writer writer(file, lerobot_schema(), std::move(options));
  for (int g = 0; g < groups; ++g) writer.write_row_group(lerobot_columns(g * rows_per_group, rows_per_group));
  writer.close();
}

}  // namespace fibertune::parquet::testing
