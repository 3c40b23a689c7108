#include "serve/obs_map.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <filesystem>

#include "core/error.h"
#include "core/json_file.h"
#include "core/shape_text.h"

namespace fibertune::serve {
namespace {

const Value& require(const Message& m, const std::string& key) {
  const auto it = m.find(key);
  if (it != m.end()) return it->second;
  std::string keys;
  for (const auto& [k, v] : m) keys += (keys.empty() ? "" : ", ") + k;
  fail("serve: the observation has no '", key, "' (it has ", keys.empty() ? "no keys" : keys, ")");
}

ObsMap map_from_file(const std::filesystem::path& file) {
  const auto j = read_json_file(file);
  ObsMap m{file.string(), {}, {}, {}};
  const auto text = [&](const nlohmann::json& v, const char* field) {
    check(v.is_string() && !v.get<std::string>().empty(), "serve: ", file.string(), ": '", field,
          "' must be a non-empty string");
    return v.get<std::string>();
  };
  check(j.is_object() && j.contains("images") && j["images"].is_array() && j.contains("state") && j.contains("prompt"),
        "serve: ", file.string(), ": an observation map is {\"images\": [key, ...], \"state\": key, \"prompt\": key}");
  for (const auto& k : j["images"]) m.image_keys.push_back(text(k, "images"));
  m.state_key = text(j["state"], "state");
  m.prompt_key = text(j["prompt"], "prompt");
  return m;
}

}  // namespace

ObsMap obs_map(std::string_view name_or_file, const std::vector<std::string>& camera_keys) {
  if (name_or_file == "libero")
    return {"libero", {"observation/image", "observation/wrist_image"}, "observation/state", "prompt"};
  if (name_or_file == "calvin") return {"calvin", {"rgb_obs/rgb_static", "rgb_obs/rgb_gripper"}, "robot_obs", "prompt"};
  if (name_or_file == "lerobot") return {"lerobot", camera_keys, "observation.state", "task"};
  const std::filesystem::path file(name_or_file);
  check(std::filesystem::is_regular_file(file), "serve: unknown observation map '", name_or_file,
        "' (expected libero, calvin, lerobot or a JSON file)");
  return map_from_file(file);
}

eval::Image image_of(const NdArray& a, std::string_view key) {
  const auto& s = a.shape;
  check(s.size() == 3 && (s[2] == 3 || s[0] == 3), "serve: '", key, "' has shape ", shape_text(s),
        ", expected an RGB image [H, W, 3] or [3, H, W]");
  const bool chw = s[2] != 3;
  const int64_t h = chw ? s[1] : s[0], w = chw ? s[2] : s[1];
  check(h >= 1 && w >= 1, "serve: '", key, "' has an empty image ", shape_text(s));
  const bool bytes = a.dtype == "|u1" || a.dtype == "<u1" || a.dtype == "=u1";
  check(bytes || (a.dtype.size() >= 2 && a.dtype[1] == 'f'), "serve: '", key, "' has dtype ", a.dtype,
        ", expected uint8 (|u1) or float in [0, 1] (<f4, <f8)");
  eval::Image image{static_cast<int>(w), static_cast<int>(h), std::vector<uint8_t>(static_cast<size_t>(h * w * 3))};
  const auto* raw = reinterpret_cast<const uint8_t*>(a.data.data());
  if (bytes && !chw) {  // as the examples send them
    std::memcpy(image.rgb.data(), raw, image.rgb.size());
    return image;
  }
  std::vector<float> values;
  if (!bytes) values = to_floats(a, key);
  for (int64_t y = 0; y < h; ++y)
    for (int64_t x = 0; x < w; ++x)
      for (int64_t c = 0; c < 3; ++c) {
        const int64_t src = chw ? (c * h + y) * w + x : (y * w + x) * 3 + c;
        // openpi _parse_image: (255 * image).astype(np.uint8), here clamped first.
        image.rgb[static_cast<size_t>((y * w + x) * 3 + c)] =
            bytes ? raw[src]
                  : static_cast<uint8_t>(std::clamp(values[static_cast<size_t>(src)] * 255.0f, 0.0f, 255.0f));
      }
  return image;
}

PolicyQuery policy_query(const Message& message, const ObsMap& map, const PolicyInputs& inputs) {
  PolicyQuery q;
  const auto& prompt = require(message, map.prompt_key);
  const auto* text = std::get_if<std::string>(&prompt);
  check(text != nullptr, "serve: '", map.prompt_key, "' must be text");
  q.obs.task = *text;

  const auto* state = std::get_if<NdArray>(&require(message, map.state_key));
  check(state != nullptr && state->shape.size() == 1, "serve: '", map.state_key, "' must be a 1-D numeric array");
  q.obs.state = to_floats(*state, map.state_key);
  check(static_cast<int64_t>(q.obs.state.size()) == inputs.state_dim, "serve: '", map.state_key, "' has ",
        q.obs.state.size(), " values, the policy takes ", inputs.state_dim);
  for (float v : q.obs.state) check(std::isfinite(v), "serve: '", map.state_key, "' holds a non-finite value");

  for (size_t slot = 0; slot < map.image_keys.size() && slot < inputs.camera_names.size(); ++slot) {
    if (inputs.camera_names[slot].empty()) continue;
    const auto& key = map.image_keys[slot];
    const auto* image = std::get_if<NdArray>(&require(message, key));
    check(image != nullptr, "serve: '", key, "' must be an image array");
    q.obs.images[inputs.camera_names[slot]] = image_of(*image, key);
  }

  if (const auto it = message.find(std::string(kSampleSeedKey)); it != message.end()) {
    const auto* seed = std::get_if<int64_t>(&it->second);
    check(seed != nullptr, "serve: '", kSampleSeedKey, "' must be an integer");
    q.sample_seed = static_cast<uint64_t>(*seed);  // the 64-bit pattern, as the client wrote it
  }
  return q;
}

Message observation_message(const eval::Observation& obs, const ObsMap& map,
                            const std::vector<std::string>& camera_names, std::optional<uint64_t> sample_seed) {
  Message m;
  m[map.prompt_key] = obs.task;
  m[map.state_key] = float32_array({static_cast<int64_t>(obs.state.size())}, obs.state.data());
  for (size_t slot = 0; slot < map.image_keys.size() && slot < camera_names.size(); ++slot) {
    const auto it = obs.images.find(camera_names[slot]);
    if (it == obs.images.end()) continue;
    const auto& image = it->second;
    NdArray a{"|u1", {image.height, image.width, 3}, {}};
    a.data.assign(reinterpret_cast<const char*>(image.rgb.data()), image.rgb.size());
    m[map.image_keys[slot]] = std::move(a);
  }
  // The seed's 64-bit pattern as a signed integer (the decoder keeps integers as int64).
  if (sample_seed) m[std::string(kSampleSeedKey)] = static_cast<int64_t>(*sample_seed);
  return m;
}

}  // namespace fibertune::serve
