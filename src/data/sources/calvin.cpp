#include "data/sources/calvin.h"

#include <cctype>
#include <cmath>
#include <cstring>

#include <fmt/format.h>

#include "core/error.h"
#include "io/numpy/npy.h"
#include "io/numpy/npz.h"
#include "io/numpy/pickle.h"

namespace fibertune {
namespace {

namespace fs = std::filesystem;

// "episode_0000123.npz" -> 123; -1 for other names.
int64_t frame_number(const std::string& name) {
  constexpr std::string_view kPrefix = "episode_", kSuffix = ".npz";
  if (name.size() <= kPrefix.size() + kSuffix.size() || name.compare(0, kPrefix.size(), kPrefix) != 0 ||
      name.compare(name.size() - kSuffix.size(), kSuffix.size(), kSuffix) != 0)
    return -1;
  int64_t n = 0;
  for (size_t i = kPrefix.size(); i < name.size() - kSuffix.size(); ++i) {
    if (!std::isdigit(static_cast<unsigned char>(name[i])) || n > (int64_t{1} << 40)) return -1;
    n = n * 10 + (name[i] - '0');
  }
  return n;
}

// A frame index held as a Python int or a NumPy integer scalar (a 0-d array).
int64_t to_index(const numpy::PyValue& v, const std::string& where) {
  if (v.is<int64_t>()) return v.as_int();
  if (v.is<numpy::Array>() && v.as_array().numel() == 1) {
    const numpy::DType t = v.as_array().dtype();
    check(t != numpy::DType::kFloat16 && t != numpy::DType::kFloat32 && t != numpy::DType::kFloat64 &&
              t != numpy::DType::kBool,
          where, ": a frame index is a ", numpy::dtype_descr(t), " scalar, expected an integer");
    return static_cast<int64_t>(v.as_array().to_doubles()[0]);
  }
  fail(where, ": a frame index is a ", v.type_name(), ", expected an int");
}

const std::vector<numpy::PyValue>& as_sequence(const numpy::PyValue& v, const std::string& where) {
  if (v.is<numpy::PyList>()) return v.as_list();
  if (v.is<numpy::PyTuple>()) return v.as_tuple();
  if (v.is<numpy::PyObjectArray>()) return v.as_object_array().items;
  fail(where, " is a ", v.type_name(), ", expected a list");
}

const numpy::PyValue& member(const numpy::PyValue& dict, const std::string& key, const std::string& where) {
  check(dict.is<numpy::PyDict>(), where, " is a ", dict.type_name(), ", expected a dict");
  const numpy::PyValue* v = dict.as_dict().find(key);
  check(v != nullptr, where, ": no key '", key, "'");
  return *v;
}

std::vector<CalvinSource::Window> read_language_windows(const fs::path& path) {
  const std::string where = path.string();
  numpy::PyValue root = numpy::read_object_npy(path);
  if (root.is<numpy::PyObjectArray>()) root = numpy::PyValue(root.item());
  const auto& language = member(root, "language", where);
  const auto& info = member(root, "info", where);
  const auto& ann = as_sequence(member(language, "ann", where + ": language"), where + ": language.ann");
  const auto& indx = as_sequence(member(info, "indx", where + ": info"), where + ": info.indx");
  check(ann.size() == indx.size(), where, ": language.ann has ", ann.size(), " entries but info.indx has ",
        indx.size());
  std::vector<CalvinSource::Window> windows;
  for (size_t i = 0; i < indx.size(); ++i) {
    const std::string at = where + ": info.indx[" + std::to_string(i) + "]";
    const auto* pair = &indx[i];
    std::vector<int64_t> bounds;
    if (pair->is<numpy::Array>()) {  // a window stored as a NumPy array of two integers
      for (double x : pair->as_array().to_doubles()) {
        check(std::floor(x) == x, at, ": frame index ", x, " is not an integer");
        bounds.push_back(static_cast<int64_t>(x));
      }
    } else {
      for (const auto& v : as_sequence(*pair, at)) bounds.push_back(to_index(v, at));
    }
    check(bounds.size() == 2, at, ": has ", bounds.size(), " elements, expected (start, end)");
    check(ann[i].is<std::string>(), where, ": language.ann[", i, "] is a ", ann[i].type_name(), ", expected a str");
    windows.push_back({bounds[0], bounds[1], ann[i].as_str()});
  }
  return windows;
}

std::vector<CalvinSource::Window> read_segments(const fs::path& path, const std::string& task) {
  const numpy::Array ids = numpy::read_npy(path);
  check(ids.ndim() == 2 && ids.shape()[1] == 2, path.string(), ": shape ", ids.shape_string(),
        ", expected (N, 2) [start, end] rows");
  const auto values = ids.to_doubles();
  std::vector<CalvinSource::Window> windows;
  for (size_t i = 0; i + 1 < values.size(); i += 2)
    windows.push_back({static_cast<int64_t>(values[i]), static_cast<int64_t>(values[i + 1]), task});
  return windows;
}

// A numeric npz array as a float32 vector [D], checked against `width` (-1: any).
torch::Tensor read_vector(const numpy::NpzFile& npz, const std::string& key, int64_t width) {
  const numpy::Array a = npz.read(key);
  check(a.dtype() != numpy::DType::kBool, npz.path().string(), ": array '", key, "' is bool, expected numbers");
  check(a.ndim() == 1 && (width < 0 || a.shape()[0] == width), npz.path().string(), ": array '", key, "' has shape ",
        a.shape_string(), width < 0 ? ", expected a vector" : ", expected (" + std::to_string(width) + ",)");
  const auto values = a.to_doubles();
  return torch::tensor(values, torch::kDouble).to(torch::kFloat);
}

// A uint8 RGB npz array [H, W, 3], checked against `hw` when given.
numpy::Array read_rgb(const numpy::NpzFile& npz, const std::string& key, const std::vector<int64_t>& hw) {
  numpy::Array a = npz.read(key);
  check(a.dtype() == numpy::DType::kUInt8, npz.path().string(), ": array '", key, "' is ",
        numpy::dtype_descr(a.dtype()), ", expected uint8 RGB");
  check(a.ndim() == 3 && a.shape()[2] == 3, npz.path().string(), ": array '", key, "' has shape ", a.shape_string(),
        ", expected (H, W, 3)");
  check(hw.empty() || (a.shape()[0] == hw[0] && a.shape()[1] == hw[1]), npz.path().string(), ": array '", key,
        "' has shape ", a.shape_string(), " but the first frame's is (", hw.empty() ? 0 : hw[0], ", ",
        hw.empty() ? 0 : hw[1], ", 3)");
  return a;
}

}  // namespace

CalvinSource::CalvinSource(const fs::path& dir, CalvinOptions options) : options_(std::move(options)), dir_(dir) {
  std::error_code ec;
  check(fs::is_directory(dir, ec), dir.string(), ": not a folder (CALVIN data is a folder of episode_XXXXXXX.npz)");
  check(options_.action_source == "rel_actions" || options_.action_source == "actions",
        "CALVIN: action source must be rel_actions or actions, got '", options_.action_source, "'");
  for (const auto& entry : fs::directory_iterator(dir)) {
    if (!entry.is_regular_file()) continue;
    if (const int64_t n = frame_number(entry.path().filename().string()); n >= 0) frames_[n] = entry.path();
  }
  check(!frames_.empty(), dir.string(), ": no episode_XXXXXXX.npz frames");

  const fs::path lang = dir / options_.lang_folder / "auto_lang_ann.npy";
  const fs::path segments = dir / "ep_start_end_ids.npy";
  if (options_.use_language && fs::exists(lang, ec)) {
    windows_ = read_language_windows(lang);
    annotated_ = true;
  } else {
    check(fs::exists(segments, ec), dir.string(), ": neither ", (options_.lang_folder + "/auto_lang_ann.npy"),
          " nor ep_start_end_ids.npy; cannot tell where episodes start");
    windows_ = read_segments(segments, options_.unannotated_task);
  }
  const fs::path& source = annotated_ ? lang : segments;
  check(!windows_.empty(), source.string(), ": holds no episodes");
  for (size_t i = 0; i < windows_.size(); ++i) {
    const Window& w = windows_[i];
    check(w.start <= w.end, source.string(), ": episode ", i, " is [", w.start, ", ", w.end, "], start after end");
    for (int64_t f = w.start; f <= w.end; ++f) {
      check(frames_.count(f), frame_path(f).string(), ": missing (episode ", i, " of ", source.filename().string(),
            " spans frames [", w.start, ", ", w.end, "])");
    }
  }

  // Feature shapes from the first frame of the first episode.
  const numpy::NpzFile first(frames_.at(windows_.front().start));
  const numpy::Array rgb_static = read_rgb(first, "rgb_static", {});
  const numpy::Array rgb_gripper = read_rgb(first, "rgb_gripper", {});
  read_vector(first, "robot_obs", 15);
  read_vector(first, options_.action_source, 7);
  has_environment_ = !options_.environment_key.empty() && first.contains("scene_obs");
  features_ = {
      camera_feature(options_.static_key, rgb_static.shape()[0], rgb_static.shape()[1]),
      camera_feature(options_.gripper_key, rgb_gripper.shape()[0], rgb_gripper.shape()[1]),
      vector_feature(options_.state_key, {"tcp_pos.x", "tcp_pos.y", "tcp_pos.z", "tcp_euler.x", "tcp_euler.y",
                                          "tcp_euler.z", "gripper_width", "joint_1", "joint_2", "joint_3", "joint_4",
                                          "joint_5", "joint_6", "joint_7", "gripper_action"}),
  };
  if (has_environment_) {
    const int64_t d = read_vector(first, "scene_obs", -1).size(0);
    std::vector<std::string> names;
    for (int64_t j = 0; j < d; ++j) names.push_back("scene_obs." + std::to_string(j));
    features_.push_back(vector_feature(options_.environment_key, std::move(names)));
  }
  const bool relative = options_.action_source == "rel_actions";
  features_.push_back(vector_feature(
      options_.action_key,
      relative ? std::vector<std::string>{"delta_tcp_pos.x", "delta_tcp_pos.y", "delta_tcp_pos.z", "delta_tcp_euler.x",
                                          "delta_tcp_euler.y", "delta_tcp_euler.z", "gripper"}
               : std::vector<std::string>{"tcp_pos.x", "tcp_pos.y", "tcp_pos.z", "tcp_euler.x", "tcp_euler.y",
                                          "tcp_euler.z", "gripper"}));
}

fs::path CalvinSource::frame_path(int64_t index) const { return dir_ / fmt::format("episode_{:07}.npz", index); }

std::string CalvinSource::describe(int64_t i) const {
  check(i >= 0 && i < num_episodes(), "CALVIN: episode ", i, " out of range (", num_episodes(), " episodes)");
  const Window& w = windows_[static_cast<size_t>(i)];
  return dir_.string() + ": frames [" + std::to_string(w.start) + ", " + std::to_string(w.end) + "]";
}

Episode CalvinSource::read_episode(int64_t i) const {
  const std::string where = describe(i);
  const Window& w = windows_[static_cast<size_t>(i)];
  const int64_t T = w.end - w.start + 1;
  const auto& s = features_[0].shape;
  const auto& g = features_[1].shape;
  auto rgb_static = torch::empty({T, s[0], s[1], 3}, torch::kByte);
  auto rgb_gripper = torch::empty({T, g[0], g[1], 3}, torch::kByte);
  const int64_t env_width = has_environment_ ? features_[3].shape[0] : 0;
  auto state = torch::empty({T, 15}, torch::kFloat);
  auto action = torch::empty({T, 7}, torch::kFloat);
  auto environment = torch::empty({T, env_width}, torch::kFloat);
  for (int64_t t = 0; t < T; ++t) {
    const auto it = frames_.find(w.start + t);
    check(it != frames_.end(), frame_path(w.start + t).string(), ": missing");
    const numpy::NpzFile npz(it->second);
    const numpy::Array a = read_rgb(npz, "rgb_static", {s[0], s[1]});
    std::memcpy(rgb_static[t].data_ptr<uint8_t>(), a.bytes().data(), a.bytes().size());
    const numpy::Array b = read_rgb(npz, "rgb_gripper", {g[0], g[1]});
    std::memcpy(rgb_gripper[t].data_ptr<uint8_t>(), b.bytes().data(), b.bytes().size());
    state[t] = read_vector(npz, "robot_obs", 15);
    action[t] = read_vector(npz, options_.action_source, 7);
    if (has_environment_) environment[t] = read_vector(npz, "scene_obs", env_width);
  }
  Episode episode;
  episode.task = w.task;
  episode.cameras[options_.static_key] = rgb_static;
  episode.cameras[options_.gripper_key] = rgb_gripper;
  episode.features[options_.state_key] = state;
  episode.features[options_.action_key] = action;
  if (has_environment_) episode.features[options_.environment_key] = environment;
  check_episode_matches(episode, features_, where);
  return episode;
}

}  // namespace fibertune
