#include "data/lerobot/tables.h"

#include <algorithm>
#include <cstring>
#include <fstream>
#include <functional>

#include <nlohmann/json.hpp>

#include "core/error.h"
#include "core/json_file.h"
#include "io/parquet/reader.h"
#include "io/parquet/writer.h"

namespace fibertune {
namespace {

using Json = nlohmann::json;
namespace fs = std::filesystem;
using parquet::Column;
using parquet::ValueType;

template <typename T>
Column flat(std::vector<T> values) {
  Column c;
  c.num_rows = static_cast<int64_t>(values.size());
  c.values = std::move(values);
  return c;
}

template <typename T>
Column list(const std::vector<std::vector<T>>& rows) {
  Column c;
  c.num_rows = static_cast<int64_t>(rows.size());
  std::vector<T> values;
  c.offsets.push_back(0);
  for (const auto& r : rows) {
    values.insert(values.end(), r.begin(), r.end());
    c.offsets.push_back(static_cast<int64_t>(values.size()));
  }
  c.values = std::move(values);
  return c;
}

std::vector<double> doubles_of(const torch::Tensor& t) {
  const auto x = t.to(torch::kDouble).contiguous().reshape({-1});
  return {x.data_ptr<double>(), x.data_ptr<double>() + x.numel()};
}

// Column access with the checks every metadata table needs.
class TableReader {
 public:
  explicit TableReader(const fs::path& path) : reader_(parquet::Reader::open(path)), file_(path.string()) {}

  int64_t rows() const { return reader_.num_rows(); }
  bool has(const std::string& name) const { return reader_.has_column(name); }

  const parquet::ColumnDescriptor& require(const std::string& name) const {
    check(reader_.has_column(name), file_, ": missing column '", name, "'");
    return reader_.column(name);
  }

  Column read(const std::string& name, bool want_list) const {
    const auto& d = require(name);
    check(d.is_list() == want_list, file_, ": column '", name, "' is ", d.is_list() ? "a list" : "flat", ", expected ",
          want_list ? "a list" : "a flat column");
    auto c = reader_.read_column(name);
    for (int64_t r = 0; r < c.num_rows; ++r) check(!c.is_null(r), file_, ": column '", name, "' is null at row ", r);
    return c;
  }

  std::vector<int64_t> integers(const std::string& name) const {
    const auto c = read(name, false);
    if (const auto* v = std::get_if<std::vector<int64_t>>(&c.values)) return *v;
    if (const auto* v = std::get_if<std::vector<int32_t>>(&c.values)) return {v->begin(), v->end()};
    fail(file_, ": column '", name, "' is ", parquet::to_string(reader_.column(name).type), ", expected INT64");
  }

  std::vector<double> numbers(const std::string& name) const {
    const auto c = read(name, false);
    if (const auto* v = std::get_if<std::vector<double>>(&c.values)) return *v;
    if (const auto* v = std::get_if<std::vector<float>>(&c.values)) return {v->begin(), v->end()};
    fail(file_, ": column '", name, "' is ", parquet::to_string(reader_.column(name).type), ", expected DOUBLE");
  }

  std::vector<std::string> strings(const std::string& name) const {
    const auto c = read(name, false);
    const auto* v = std::get_if<std::vector<std::string>>(&c.values);
    check(v != nullptr, file_, ": column '", name, "' does not hold strings");
    return *v;
  }

  std::vector<std::vector<std::string>> string_lists(const std::string& name) const {
    const auto c = read(name, true);
    const auto* v = std::get_if<std::vector<std::string>>(&c.values);
    check(v != nullptr, file_, ": column '", name, "' does not hold lists of strings");
    std::vector<std::vector<std::string>> out(static_cast<size_t>(c.num_rows));
    for (int64_t r = 0; r < c.num_rows; ++r)
      out[static_cast<size_t>(r)].assign(v->begin() + c.offsets[static_cast<size_t>(r)],
                                         v->begin() + c.offsets[static_cast<size_t>(r) + 1]);
    return out;
  }

  const std::string& file() const { return file_; }

 private:
  parquet::Reader reader_;
  std::string file_;
};

// Reads a file of one JSON object per line; blank lines are skipped.
std::vector<Json> read_jsonl(const fs::path& path) {
  // Episode tables of large datasets run to hundreds of megabytes; the depth limit stays.
  JsonLimits limits;
  limits.max_bytes = fibertune::limits().jsonl_max_bytes;
  return read_jsonl_file(path, limits);
}

int64_t json_integer(const Json& o, const char* field, const std::string& where) {
  const auto it = o.find(field);
  check(it != o.end() && it->is_number_integer() && it->get<int64_t>() >= 0, where, ": field '", field,
        "' must be a non-negative integer");
  return it->get<int64_t>();
}

// Nested lists of numbers -> float64 tensor of the nesting's shape.
torch::Tensor tensor_of(const Json& value, const std::string& where) {
  std::vector<int64_t> shape;
  for (const Json* p = &value; p->is_array(); p = &p->front()) {
    shape.push_back(static_cast<int64_t>(p->size()));
    if (p->empty()) break;
  }
  std::vector<double> values;
  std::function<void(const Json&, size_t)> walk = [&](const Json& v, size_t depth) {
    if (depth == shape.size()) {
      check(v.is_number(), where, ": expected a number, got ", v.type_name());
      values.push_back(v.get<double>());
      return;
    }
    check(v.is_array() && static_cast<int64_t>(v.size()) == shape[depth], where, ": not a rectangular list");
    for (const auto& item : v) walk(item, depth + 1);
  };
  walk(value, 0);
  return torch::tensor(values, torch::kDouble).reshape(shape);
}

}  // namespace

void write_tasks_parquet(const fs::path& path, const std::vector<std::string>& tasks) {
  parquet::SchemaBuilder schema;
  schema.column("task_index", ValueType::kInt64).column("task", ValueType::kString);
  // What pyarrow records for a DataFrame indexed by `task` (pandas.DataFrame.to_parquet).
  const Json pandas = {{"index_columns", {"task"}},
                       {"column_indexes", Json::array()},
                       {"columns",
                        {{{"name", "task_index"},
                          {"field_name", "task_index"},
                          {"pandas_type", "int64"},
                          {"numpy_type", "int64"},
                          {"metadata", nullptr}},
                         {{"name", "task"},
                          {"field_name", "task"},
                          {"pandas_type", "unicode"},
                          {"numpy_type", "object"},
                          {"metadata", nullptr}}}},
                       {"creator", {{"library", "fibertune"}, {"version", "0.1.0"}}},
                       {"pandas_version", "2.0.0"}};
  parquet::WriterOptions options;
  options.key_value_metadata.push_back({"pandas", pandas.dump()});
  fs::create_directories(path.parent_path());
  parquet::Writer writer(path, schema, options);
  std::vector<int64_t> indices(tasks.size());
  for (size_t i = 0; i < tasks.size(); ++i) indices[i] = static_cast<int64_t>(i);
  const std::vector<Column> columns = {flat(indices), flat(tasks)};
  writer.write_row_group(columns);
  writer.close();
}

std::vector<std::string> read_tasks_parquet(const fs::path& path) {
  check(fs::exists(path), path.string(), ": missing (the dataset's task list)");
  const TableReader t(path);
  const auto indices = t.integers("task_index");
  // The index column is `task` as LeRobot writes it, `__index_level_0__` for an unnamed index.
  const auto names = t.strings(t.has("task") || !t.has("__index_level_0__") ? "task" : "__index_level_0__");
  std::vector<std::string> tasks(indices.size());
  std::vector<bool> seen(indices.size(), false);
  for (size_t r = 0; r < indices.size(); ++r) {
    const int64_t i = indices[r];
    check(i >= 0 && i < static_cast<int64_t>(indices.size()) && !seen[static_cast<size_t>(i)], t.file(), ": row ", r,
          ": task_index ", i, " is out of range or repeated (", indices.size(), " tasks)");
    seen[static_cast<size_t>(i)] = true;
    tasks[static_cast<size_t>(i)] = names[r];
  }
  return tasks;
}

void write_episodes_parquet(const fs::path& path, const std::vector<EpisodeRecord>& episodes,
                            const std::vector<std::string>& cameras, const std::vector<std::string>& stat_features) {
  parquet::SchemaBuilder schema;
  std::vector<Column> columns;
  auto int_column = [&](const std::string& name, const std::function<int64_t(const EpisodeRecord&)>& get) {
    schema.column(name, ValueType::kInt64);
    std::vector<int64_t> v;
    for (const auto& e : episodes) v.push_back(get(e));
    columns.push_back(flat(std::move(v)));
  };
  auto double_column = [&](const std::string& name, const std::function<double(const EpisodeRecord&)>& get) {
    schema.column(name, ValueType::kDouble);
    std::vector<double> v;
    for (const auto& e : episodes) v.push_back(get(e));
    columns.push_back(flat(std::move(v)));
  };
  int_column("episode_index", [](const auto& e) { return e.episode_index; });
  schema.list("tasks", ValueType::kString);
  {
    std::vector<std::vector<std::string>> rows;
    for (const auto& e : episodes) rows.push_back(e.tasks);
    columns.push_back(list(rows));
  }
  int_column("length", [](const auto& e) { return e.length; });
  int_column("data/chunk_index", [](const auto& e) { return e.data_chunk; });
  int_column("data/file_index", [](const auto& e) { return e.data_file; });
  int_column("dataset_from_index", [](const auto& e) { return e.from; });
  int_column("dataset_to_index", [](const auto& e) { return e.to; });
  for (const auto& key : cameras) {
    const std::string p = "videos/" + key + "/";
    int_column(p + "chunk_index", [&](const auto& e) { return e.videos.at(key).chunk; });
    int_column(p + "file_index", [&](const auto& e) { return e.videos.at(key).file; });
    double_column(p + "from_timestamp", [&](const auto& e) { return e.videos.at(key).from_timestamp; });
    double_column(p + "to_timestamp", [&](const auto& e) { return e.videos.at(key).to_timestamp; });
  }
  for (const auto& feature : stat_features) {
    for (const auto& stat : stat_names()) {
      const std::string name = "stats/" + feature + "/" + stat;
      bool all = true;
      for (const auto& e : episodes) {
        const auto it = e.stats.find(feature);
        all = all && it != e.stats.end() && stat_by_name(it->second, stat).defined();
      }
      if (!all) continue;
      if (stat == "count") {
        schema.list(name, ValueType::kInt64);
        std::vector<std::vector<int64_t>> rows;
        for (const auto& e : episodes) {
          std::vector<int64_t> row;
          for (double x : doubles_of(e.stats.at(feature).count)) row.push_back(static_cast<int64_t>(x));
          rows.push_back(row);
        }
        columns.push_back(list(rows));
      } else {
        schema.list(name, ValueType::kDouble);
        std::vector<std::vector<double>> rows;
        for (const auto& e : episodes) rows.push_back(doubles_of(stat_by_name(e.stats.at(feature), stat)));
        columns.push_back(list(rows));
      }
    }
  }
  int_column("meta/episodes/chunk_index", [](const auto&) { return int64_t{0}; });
  int_column("meta/episodes/file_index", [](const auto&) { return int64_t{0}; });
  fs::create_directories(path.parent_path());
  parquet::Writer writer(path, schema);
  writer.write_row_group(columns);
  writer.close();
}

std::vector<EpisodeRecord> read_episodes_parquet(const fs::path& path, const std::vector<std::string>& cameras) {
  const TableReader t(path);
  const auto index = t.integers("episode_index");
  const auto tasks = t.string_lists("tasks");
  const auto length = t.integers("length");
  const auto chunk = t.integers("data/chunk_index");
  const auto file = t.integers("data/file_index");
  const auto from = t.integers("dataset_from_index");
  const auto to = t.integers("dataset_to_index");
  std::vector<EpisodeRecord> out(index.size());
  for (size_t r = 0; r < out.size(); ++r) {
    auto& e = out[r];
    e.episode_index = index[r];
    e.tasks = tasks[r];
    e.length = length[r];
    e.data_chunk = chunk[r];
    e.data_file = file[r];
    e.from = from[r];
    e.to = to[r];
  }
  for (const auto& key : cameras) {
    const std::string p = "videos/" + key + "/";
    const auto vchunk = t.integers(p + "chunk_index");
    const auto vfile = t.integers(p + "file_index");
    const auto vfrom = t.numbers(p + "from_timestamp");
    const auto vto = t.numbers(p + "to_timestamp");
    for (size_t r = 0; r < out.size(); ++r) out[r].videos[key] = {vchunk[r], vfile[r], vfrom[r], vto[r]};
  }
  return out;
}

std::vector<std::string> read_tasks_jsonl(const fs::path& path) {
  const auto lines = read_jsonl(path);
  std::vector<std::string> tasks(lines.size());
  std::vector<bool> seen(lines.size(), false);
  for (size_t n = 0; n < lines.size(); ++n) {
    const std::string where = path.string() + ": entry " + std::to_string(n);
    const int64_t i = json_integer(lines[n], "task_index", where);
    check(lines[n].contains("task") && lines[n]["task"].is_string(), where, ": field 'task' must be a string");
    check(i < static_cast<int64_t>(lines.size()) && !seen[static_cast<size_t>(i)], where, ": task_index ", i,
          " is out of range or repeated (", lines.size(), " tasks)");
    seen[static_cast<size_t>(i)] = true;
    tasks[static_cast<size_t>(i)] = lines[n]["task"].get<std::string>();
  }
  return tasks;
}

std::vector<EpisodeRecord> read_episodes_jsonl(const fs::path& path) {
  const auto lines = read_jsonl(path);
  std::vector<EpisodeRecord> out;
  for (size_t n = 0; n < lines.size(); ++n) {
    const std::string where = path.string() + ": entry " + std::to_string(n);
    EpisodeRecord e;
    e.episode_index = json_integer(lines[n], "episode_index", where);
    e.length = json_integer(lines[n], "length", where);
    check(e.length > 0, where, ": episode ", e.episode_index, " has length 0");
    const auto it = lines[n].find("tasks");
    check(it != lines[n].end() && it->is_array(), where, ": field 'tasks' must be a list of strings");
    for (const auto& task : *it) {
      check(task.is_string(), where, ": field 'tasks' must be a list of strings");
      e.tasks.push_back(task.get<std::string>());
    }
    out.push_back(std::move(e));
  }
  std::sort(out.begin(), out.end(), [](const auto& a, const auto& b) { return a.episode_index < b.episode_index; });
  int64_t from = 0;
  for (size_t i = 0; i < out.size(); ++i) {
    check(i == 0 || out[i].episode_index != out[i - 1].episode_index, path.string(), ": episode ", out[i].episode_index,
          " is listed twice");
    out[i].from = from;
    out[i].to = from + out[i].length;
    from = out[i].to;
  }
  return out;
}

std::map<int64_t, StatsTable> read_episodes_stats_jsonl(const fs::path& path) {
  std::map<int64_t, StatsTable> out;
  const auto lines = read_jsonl(path);
  for (size_t n = 0; n < lines.size(); ++n) {
    const std::string where = path.string() + ": entry " + std::to_string(n);
    const int64_t ep = json_integer(lines[n], "episode_index", where);
    const auto it = lines[n].find("stats");
    check(it != lines[n].end() && it->is_object(), where, ": field 'stats' must be an object");
    StatsTable table;
    for (const auto& [feature, entry] : it->items()) {
      check(entry.is_object(), where, ": stats of '", feature, "' must be an object");
      FeatureStats s;
      for (const auto& name : stat_names())
        if (entry.contains(name)) stat_by_name(s, name) = tensor_of(entry[name], where + ": '" + feature + "' " + name);
      table.emplace(feature, std::move(s));
    }
    out[ep] = std::move(table);
  }
  return out;
}

}  // namespace fibertune
