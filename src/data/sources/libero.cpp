#include "data/sources/libero.h"

#include <algorithm>
#include <cctype>

#include <nlohmann/json.hpp>

#include "core/error.h"
#include "core/json_file.h"
#include "io/hdf5/hdf5.h"

namespace fibertune {
namespace {

namespace fs = std::filesystem;

// "demo_12" -> 12; -1 for anything else.
int64_t demo_number(const std::string& name) {
  constexpr std::string_view kPrefix = "demo_";
  if (name.size() <= kPrefix.size() || name.compare(0, kPrefix.size(), kPrefix) != 0) return -1;
  int64_t n = 0;
  for (size_t i = kPrefix.size(); i < name.size(); ++i) {
    if (!std::isdigit(static_cast<unsigned char>(name[i])) || n > (int64_t{1} << 40)) return -1;
    n = n * 10 + (name[i] - '0');
  }
  return n;
}

std::string join_instruction(const nlohmann::json& value, const std::string& where) {
  if (value.is_string()) return value.get<std::string>();
  check(value.is_array() && !value.empty(), where, ": \"language_instruction\" is neither a string nor a list");
  // ref: LIBERO scripts: "".join(problem_info["language_instruction"]) — a list of single
  // characters joins to the sentence; a list of words needs the spaces back.
  bool characters = true;
  for (const auto& v : value) {
    check(v.is_string(), where, ": \"language_instruction\" holds a non-string");
    characters = characters && v.get<std::string>().size() <= 1;
  }
  std::string out;
  for (const auto& v : value) {
    if (!characters && !out.empty()) out += ' ';
    out += v.get<std::string>();
  }
  return out;
}

std::string task_text(const hdf5::File& f) {
  if (f.has_attribute("data", "language_instruction")) return f.attribute("data", "language_instruction").as_string();
  if (f.has_attribute("data", "problem_info")) {
    const hdf5::Attribute a = f.attribute("data", "problem_info");
    const nlohmann::json info = parse_json(a.as_string(), a.label);
    if (info.is_object() && info.contains("language_instruction")) {
      std::string text = join_instruction(info["language_instruction"], a.label);
      if (!text.empty()) return text;
    }
  }
  return libero_task_from_file_name(f.path());
}

// Shape of `object`, checked against `want` where want[i] >= 0 (-1: any). Returns it.
std::vector<int64_t> expect_shape(const hdf5::File& f, const std::string& object, std::vector<int64_t> want,
                                  bool image) {
  check(f.kind(object) == hdf5::ObjectKind::kDataset, f.path().string(), ": ", object,
        ": missing (every LIBERO demo has it)");
  const hdf5::DatasetInfo info = f.dataset_info(object);
  bool ok = info.shape.size() == want.size();
  for (size_t i = 0; ok && i < want.size(); ++i) ok = want[i] < 0 || want[i] == info.shape[i];
  auto text = [](const std::vector<int64_t>& s) {
    std::string out = "[";
    for (size_t i = 0; i < s.size(); ++i) out += (i ? ", " : "") + (s[i] < 0 ? std::string("*") : std::to_string(s[i]));
    return out + "]";
  };
  check(ok, f.path().string(), ": ", object, ": shape ", text(info.shape), ", expected ", text(want));
  if (image) {
    check(info.type == hdf5::ElementType::kUInt8, f.path().string(), ": ", object, ": is ",
          hdf5::element_type_name(info.type), ", expected uint8 RGB");
  } else {
    check(info.type != hdf5::ElementType::kString && info.type != hdf5::ElementType::kOther, f.path().string(), ": ",
          object, ": is ", hdf5::element_type_name(info.type), ", expected numbers");
  }
  return info.shape;
}

torch::Tensor read_floats(const hdf5::File& f, const std::string& object, int64_t length, int64_t width) {
  auto t = torch::empty({length, width}, torch::kFloat);
  f.read_into(object, hdf5::ElementType::kFloat32,
              {reinterpret_cast<std::byte*>(t.data_ptr<float>()), static_cast<size_t>(t.numel()) * sizeof(float)});
  return t;
}

torch::Tensor read_image(const hdf5::File& f, const std::string& object, const std::vector<int64_t>& shape,
                         bool rotate) {
  auto t = torch::empty(shape, torch::kByte);
  f.read_into(object, hdf5::ElementType::kUInt8,
              {reinterpret_cast<std::byte*>(t.data_ptr<uint8_t>()), static_cast<size_t>(t.numel())});
  // ref: openvla libero_utils.py get_libero_image: img[::-1, ::-1] (180 degrees).
  return rotate ? t.flip({1, 2}).contiguous() : t;
}

}  // namespace

std::string libero_task_from_file_name(const fs::path& path) {
  std::string stem = path.stem().string();
  constexpr std::string_view kSuffix = "_demo";
  if (stem.size() > kSuffix.size() && stem.compare(stem.size() - kSuffix.size(), kSuffix.size(), kSuffix) == 0)
    stem.resize(stem.size() - kSuffix.size());
  std::vector<std::string> words;
  size_t start = 0;
  while (start <= stem.size()) {
    const size_t end = std::min(stem.find('_', start), stem.size());
    if (end > start) words.push_back(stem.substr(start, end - start));
    start = end + 1;
  }
  // Scene prefixes such as LIVING_ROOM_SCENE2: words with capitals and no lower case.
  auto is_scene_word = [](const std::string& w) {
    return std::none_of(w.begin(), w.end(), [](unsigned char c) { return std::islower(c); }) &&
           std::any_of(w.begin(), w.end(), [](unsigned char c) { return std::isupper(c); });
  };
  size_t first = 0;
  while (first < words.size() && is_scene_word(words[first])) ++first;
  if (first == words.size()) first = 0;  // all capitals: keep them
  std::string out;
  for (size_t i = first; i < words.size(); ++i) out += (out.empty() ? "" : " ") + words[i];
  return out;
}

LiberoSource::LiberoSource(const fs::path& path, LiberoOptions options) : options_(std::move(options)) {
  std::error_code ec;
  if (fs::is_directory(path, ec)) {
    for (const auto& entry : fs::directory_iterator(path)) {
      const auto ext = entry.path().extension();
      if (entry.is_regular_file() && (ext == ".hdf5" || ext == ".h5")) files_.push_back(entry.path());
    }
    std::sort(files_.begin(), files_.end());
    check(!files_.empty(), path.string(), ": no .hdf5 files in this folder");
  } else {
    check(fs::exists(path, ec), path.string(), ": no such file or folder");
    files_.push_back(path);
  }

  std::vector<int64_t> agent_hw, wrist_hw;
  for (size_t fi = 0; fi < files_.size(); ++fi) {
    const hdf5::File f(files_[fi]);
    const std::string where = files_[fi].string();
    check(f.kind("data") == hdf5::ObjectKind::kGroup, where,
          ": data: missing (LIBERO files keep demos in data/demo_<n>)");
    tasks_.push_back(task_text(f));
    std::vector<std::pair<int64_t, std::string>> numbered;
    for (const auto& g : f.groups("data")) {
      if (const int64_t n = demo_number(g); n >= 0) numbered.emplace_back(n, g);
    }
    check(!numbered.empty(), where, ": data: no demo_<n> groups");
    std::sort(numbered.begin(), numbered.end());
    for (const auto& [n, name] : numbered) {
      Demo demo;
      demo.file = fi;
      demo.group = "data/" + name;
      const std::string& g = demo.group;
      demo.length = expect_shape(f, g + "/actions", {-1, 7}, false)[0];
      check(demo.length > 0, where, ": ", g, "/actions: the demo has no frames");
      const int64_t T = demo.length;
      const auto agent = expect_shape(f, g + "/obs/agentview_rgb", {T, -1, -1, 3}, true);
      const auto wrist = expect_shape(f, g + "/obs/eye_in_hand_rgb", {T, -1, -1, 3}, true);
      demo.split_pose = !f.has(g + "/obs/ee_states") && f.has(g + "/obs/ee_pos") && f.has(g + "/obs/ee_ori");
      if (demo.split_pose) {
        expect_shape(f, g + "/obs/ee_pos", {T, 3}, false);
        expect_shape(f, g + "/obs/ee_ori", {T, 3}, false);
      } else {
        expect_shape(f, g + "/obs/ee_states", {T, 6}, false);
      }
      expect_shape(f, g + "/obs/gripper_states", {T, 2}, false);
      const std::vector<int64_t> a_hw = {agent[1], agent[2]}, w_hw = {wrist[1], wrist[2]};
      if (demos_.empty()) {
        agent_hw = a_hw;
        wrist_hw = w_hw;
      }
      check(a_hw == agent_hw && w_hw == wrist_hw, where, ": ", g, ": images are ", a_hw[0], "x", a_hw[1], " / ",
            w_hw[0], "x", w_hw[1], " but the first demo's are ", agent_hw[0], "x", agent_hw[1], " / ", wrist_hw[0], "x",
            wrist_hw[1]);
      demos_.push_back(std::move(demo));
    }
  }

  features_ = {
      camera_feature(options_.image_key, agent_hw[0], agent_hw[1]),
      camera_feature(options_.wrist_key, wrist_hw[0], wrist_hw[1]),
      vector_feature(options_.state_key, {"eef_pos.x", "eef_pos.y", "eef_pos.z", "eef_axis_angle.x", "eef_axis_angle.y",
                                          "eef_axis_angle.z", "gripper_qpos.0", "gripper_qpos.1"}),
      vector_feature(options_.action_key, {"delta_pos.x", "delta_pos.y", "delta_pos.z", "delta_axis_angle.x",
                                           "delta_axis_angle.y", "delta_axis_angle.z", "gripper"}),
  };
}

std::string LiberoSource::describe(int64_t i) const {
  check(i >= 0 && i < num_episodes(), "LIBERO: episode ", i, " out of range (", num_episodes(), " demos)");
  const Demo& d = demos_[static_cast<size_t>(i)];
  return files_[d.file].string() + ": " + d.group;
}

Episode LiberoSource::read_episode(int64_t i) const {
  check(i >= 0 && i < num_episodes(), "LIBERO: episode ", i, " out of range (", num_episodes(), " demos)");
  const Demo& d = demos_[static_cast<size_t>(i)];
  const hdf5::File f(files_[d.file]);
  const std::string& g = d.group;
  const int64_t T = d.length;
  Episode episode;
  episode.task = tasks_[d.file];
  const auto& image = features_[0].shape;
  const auto& wrist = features_[1].shape;
  // Re-checked here: the file may have changed since the scan.
  const auto agent_shape = expect_shape(f, g + "/obs/agentview_rgb", {T, image[0], image[1], 3}, true);
  const auto wrist_shape = expect_shape(f, g + "/obs/eye_in_hand_rgb", {T, wrist[0], wrist[1], 3}, true);
  episode.cameras[options_.image_key] = read_image(f, g + "/obs/agentview_rgb", agent_shape, options_.rotate_180);
  episode.cameras[options_.wrist_key] = read_image(f, g + "/obs/eye_in_hand_rgb", wrist_shape, options_.rotate_180);
  torch::Tensor pose;
  if (d.split_pose) {
    pose = torch::cat({read_floats(f, g + "/obs/ee_pos", T, 3), read_floats(f, g + "/obs/ee_ori", T, 3)}, 1);
  } else {
    expect_shape(f, g + "/obs/ee_states", {T, 6}, false);
    pose = read_floats(f, g + "/obs/ee_states", T, 6);
  }
  expect_shape(f, g + "/obs/gripper_states", {T, 2}, false);
  // ref: lerobot/libero: state = eef pos (3) + axis-angle (3) + gripper qpos (2).
  episode.features[options_.state_key] = torch::cat({pose, read_floats(f, g + "/obs/gripper_states", T, 2)}, 1);
  expect_shape(f, g + "/actions", {T, 7}, false);
  episode.features[options_.action_key] = read_floats(f, g + "/actions", T, 7);
  check_episode_matches(episode, features_, describe(i));
  return episode;
}

}  // namespace fibertune
