#include "data/lerobot/info.h"

#include <algorithm>
#include <fstream>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/json.h"
#include "core/json_file.h"
#include "core/limits.h"

namespace fibertune {
namespace {

using Json = nlohmann::json;

const std::pair<FeatureType, const char*> kTypeNames[] = {
    {FeatureType::kFloat32, "float32"}, {FeatureType::kFloat64, "float64"}, {FeatureType::kInt64, "int64"},
    {FeatureType::kInt32, "int32"},     {FeatureType::kInt16, "int16"},     {FeatureType::kInt8, "int8"},
    {FeatureType::kUInt8, "uint8"},     {FeatureType::kBool, "bool"},       {FeatureType::kString, "string"},
    {FeatureType::kImage, "image"},     {FeatureType::kVideo, "video"}};

// Fields read into LeRobotInfo; everything else is kept in `extra`.
const char* const kKnownFields[] = {"codebase_version",       "robot_type",  "fps",         "total_episodes",
                                    "total_frames",           "total_tasks", "chunks_size", "data_files_size_in_mb",
                                    "video_files_size_in_mb", "data_path",   "video_path",  "features"};

FeatureType parse_feature_type(const std::string& name, const std::string& where) {
  for (const auto& [type, text] : kTypeNames)
    if (name == text) return type;
  fail(where, ": unknown dtype '", name, "'");
}

void flatten_names(const Json& names, std::vector<std::string>& out) {
  if (names.is_string()) {
    out.push_back(names.get<std::string>());
  } else if (names.is_array()) {
    for (const auto& n : names) flatten_names(n, out);
  } else if (names.is_object()) {  // {"motors": [...]} in older datasets
    for (const auto& [_, v] : names.items()) flatten_names(v, out);
  }
}

FeatureSpec parse_feature(const std::string& key, const Json& value, const std::string& file) {
  const std::string where = file + ": feature '" + key + "'";
  check(value.is_object(), where, " must be an object");
  check(value.contains("dtype") && value["dtype"].is_string(), where, " lacks a string 'dtype'");
  check(value.contains("shape") && value["shape"].is_array(), where, " lacks a list 'shape'");
  FeatureSpec spec;
  spec.key = key;
  spec.type = parse_feature_type(value["dtype"].get<std::string>(), where);
  for (const auto& d : value["shape"]) {
    check(d.is_number_integer() && d.get<int64_t>() >= 0, where, ": shape entries must be non-negative integers");
    spec.shape.push_back(d.get<int64_t>());
  }
  if (spec.is_visual())
    check(spec.shape.size() == 3, where, ": ", value["dtype"].get<std::string>(), " shape must be [H, W, C], got ",
          value["shape"].dump());
  if (value.contains("names")) flatten_names(value["names"], spec.names);
  if (value.contains("info"))
    spec.info = value["info"];
  else if (value.contains("video_info"))
    spec.info = value["video_info"];  // v2.0 spelling
  return spec;
}

Json feature_json(const FeatureSpec& f) {
  Json out = {{"dtype", feature_type_name(f.type)}, {"shape", f.shape}};
  out["names"] = f.names.empty() ? Json(nullptr) : Json(f.names);
  if (!f.info.is_null()) out["info"] = f.info;
  return out;
}

}  // namespace

std::string feature_type_name(FeatureType type) {
  for (const auto& [t, text] : kTypeNames)
    if (t == type) return text;
  return "?";
}

const FeatureSpec* LeRobotInfo::find(const std::string& key) const {
  for (const auto& f : features)
    if (f.key == key) return &f;
  return nullptr;
}

std::vector<const FeatureSpec*> LeRobotInfo::video_features() const {
  std::vector<const FeatureSpec*> out;
  for (const auto& f : features)
    if (f.type == FeatureType::kVideo) out.push_back(&f);
  return out;
}

LeRobotInfo read_lerobot_info(const std::filesystem::path& path) {
  const std::string file = path.string();
  const Json root = read_json_file(path);
  check(root.is_object(), file, ": expected a JSON object");
  LeRobotInfo info;
  const auto version = json::string_field(root, "codebase_version", file);
  if (version == "v2.1" || version == "v2.0")
    info.version = LeRobotVersion::kV21;
  else if (version == "v3.0")
    info.version = LeRobotVersion::kV30;
  else
    fail(file, ": codebase_version '", version, "' is not supported (expected v2.1 or v3.0)");
  info.robot_type = root.value("robot_type", Json()).is_string() ? root["robot_type"].get<std::string>() : "";
  info.fps = json::number_field(root, "fps", file);
  check(info.fps > 0, json::where_in(file, "fps"), ": expected a positive number, got ", info.fps);
  info.total_episodes = json::count_field(root, "total_episodes", file);
  info.total_frames = json::count_field(root, "total_frames", file);
  info.total_tasks = json::count_field(root, "total_tasks", file);
  info.chunks_size = json::count_field(root, "chunks_size", file);
  check(info.chunks_size > 0, json::where_in(file, "chunks_size"), ": expected a positive integer, got 0");
  info.data_files_size_in_mb = json::number_field_or(root, "data_files_size_in_mb", info.data_files_size_in_mb, file);
  info.video_files_size_in_mb =
      json::number_field_or(root, "video_files_size_in_mb", info.video_files_size_in_mb, file);
  info.data_path = json::string_field(root, "data_path", file);
  if (root.contains("video_path") && root["video_path"].is_string())
    info.video_path = root["video_path"].get<std::string>();
  const Json& features = json::field(root, "features", file);
  check(features.is_object(), json::where_in(file, "features"), ": expected an object, got ", features.type_name());
  for (const auto& [key, value] : features.items()) info.features.push_back(parse_feature(key, value, file));
  check(info.video_features().empty() || !info.video_path.empty(), file,
        ": video features are declared but 'video_path' is missing");
  for (const auto& [key, value] : root.items())
    if (std::find(std::begin(kKnownFields), std::end(kKnownFields), key) == std::end(kKnownFields))
      info.extra[key] = value;
  return info;
}

void write_lerobot_info(const std::filesystem::path& path, const LeRobotInfo& info) {
  Json root = info.extra.is_object() ? info.extra : Json::object();
  root["codebase_version"] = info.version == LeRobotVersion::kV30 ? "v3.0" : "v2.1";
  root["robot_type"] = info.robot_type;
  root["total_episodes"] = info.total_episodes;
  root["total_frames"] = info.total_frames;
  root["total_tasks"] = info.total_tasks;
  root["chunks_size"] = info.chunks_size;
  if (info.version == LeRobotVersion::kV30) {
    root["data_files_size_in_mb"] = info.data_files_size_in_mb;
    root["video_files_size_in_mb"] = info.video_files_size_in_mb;
  }
  root["fps"] = info.fps;
  root["data_path"] = info.data_path;
  root["video_path"] = info.video_path.empty() ? Json(nullptr) : Json(info.video_path);
  Json features = Json::object();
  for (const auto& f : info.features) features[f.key] = feature_json(f);
  root["features"] = std::move(features);
  write_file_atomically(path, root.dump(4) + "\n");
}

std::string format_path_template(const std::string& pattern, const std::map<std::string, int64_t>& integers,
                                 const std::map<std::string, std::string>& strings) {
  std::string out;
  for (size_t i = 0; i < pattern.size(); ++i) {
    if (pattern[i] != '{') {
      check(pattern[i] != '}', "path template '", pattern, "': unmatched '}'");
      out += pattern[i];
      continue;
    }
    const size_t close = pattern.find('}', i);
    check(close != std::string::npos, "path template '", pattern, "': unmatched '{'");
    const std::string field = pattern.substr(i + 1, close - i - 1);
    const size_t colon = field.find(':');
    const std::string name = field.substr(0, colon);
    const std::string spec = colon == std::string::npos ? "" : field.substr(colon + 1);
    if (const auto s = strings.find(name); s != strings.end()) {
      check(spec.empty(), "path template '", pattern, "': format '", spec, "' on string field '", name, "'");
      out += s->second;
    } else if (const auto n = integers.find(name); n != integers.end()) {
      size_t width = 0;
      if (!spec.empty()) {
        check(spec.size() >= 3 && spec.front() == '0' && spec.back() == 'd' &&
                  spec.find_first_not_of("0123456789", 1) == spec.size() - 1,
              "path template '", pattern, "': unsupported format '", spec, "' (expected {name:0Nd})");
        // A width from the file sizes a string (20 digits hold any int64): bounded before use.
        const std::string digits_spec = spec.substr(1, spec.size() - 2);
        const uint64_t max_width = limits().path_template_max_width;
        check(digits_spec.size() <= 18 && std::stoull(digits_spec) <= max_width, "path template '", pattern,
              "': width '", spec, "' is over ", max_width, " digits", limit_hint("path_template_max_width"));
        width = std::stoull(digits_spec);
      }
      check(n->second >= 0, "path template '", pattern, "': field '", name, "' is negative");
      std::string digits = std::to_string(n->second);
      if (digits.size() < width) digits.insert(0, width - digits.size(), '0');
      out += digits;
    } else {
      fail("path template '", pattern, "': no value for field '", name, "'");
    }
    i = close;
  }
  return out;
}

std::vector<FeatureSpec> default_frame_features() {
  return {{"timestamp", FeatureType::kFloat32, {1}, {}, nullptr},
          {"frame_index", FeatureType::kInt64, {1}, {}, nullptr},
          {"episode_index", FeatureType::kInt64, {1}, {}, nullptr},
          {"index", FeatureType::kInt64, {1}, {}, nullptr},
          {"task_index", FeatureType::kInt64, {1}, {}, nullptr}};
}

}  // namespace fibertune
