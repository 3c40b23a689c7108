// Which keys of a client's observation feed which input of a policy: its camera slots in
// order, its state and its prompt. Named maps follow the clients labs run:
//
//   libero   openpi examples/libero/main.py: "observation/image", "observation/wrist_image",
//            "observation/state", "prompt" (also RLinf's CALVIN bridge, which sends these keys)
//   calvin   CALVIN's own observation dict (calvin_env): "rgb_obs/rgb_static",
//            "rgb_obs/rgb_gripper", "robot_obs" (15-D), and the client's "prompt"
//   lerobot  LeRobot's dataset keys: the checkpoint's own camera keys
//            ("observation.images.front", ...), "observation.state", "task"
//   FILE     a JSON file {"images": [key, ...], "state": key, "prompt": key}
//
// Nested maps arrive flattened with '/' (serve/msgpack_numpy.h), so "rgb_obs/rgb_static" is
// CALVIN's obs["rgb_obs"]["rgb_static"].
//
// Images: uint8 HWC [H, W, 3] as the examples send them, or float CHW [3, H, W] / HWC in [0, 1]
// (openpi's _parse_image: x * 255 cast to uint8, CHW transposed), any size: the policy's own
// resize-with-pad follows. State: any numeric dtype, 1-D. Prompt: text.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "eval/env.h"
#include "serve/msgpack_numpy.h"

namespace fibertune::serve {

// The key under which fibertune's own client sends the sampling seed of each query, so a
// served policy reproduces `eval --checkpoint` exactly (eval/model_policy.h sample_seed).
// Any integer; its 64-bit pattern is the seed. Other clients leave it out and the server
// draws its own.
inline constexpr std::string_view kSampleSeedKey = "fibertune/sample_seed";

struct ObsMap {
  std::string name;                     // "libero", ..., or the file's path
  std::vector<std::string> image_keys;  // the key of each camera, in slot order
  std::string state_key;
  std::string prompt_key;
};

// The named map, or the one `name_or_file` holds as JSON. `camera_keys` are the policy's
// dataset camera keys (the lerobot map uses them). Throws fibertune::Error on an unknown name
// or a file without the three fields.
ObsMap obs_map(std::string_view name_or_file, const std::vector<std::string>& camera_keys);

// One query as the policy's code takes it.
struct PolicyQuery {
  eval::Observation obs;  // task, state, images by camera name
  std::optional<uint64_t> sample_seed;
};

// What the server knows of the policy's inputs.
struct PolicyInputs {
  std::vector<std::string> camera_names;  // observation camera name of each slot (empty: unused)
  int64_t state_dim = 0;
};

// The query `message` carries under `map`. Throws fibertune::Error ("serve: ...") naming the key
// on a missing key, a wrong dtype or shape, or a state of another width than inputs.state_dim.
PolicyQuery policy_query(const Message& message, const ObsMap& map, const PolicyInputs& inputs);

// An image as a client sends it: uint8 HWC, or float CHW / HWC in [0, 1]. Throws
// fibertune::Error naming `key` on another rank, channel count or dtype.
eval::Image image_of(const NdArray& a, std::string_view key);

// The observation as fibertune's client sends it under `map`: images uint8 HWC from
// obs.images by camera name (`camera_names` in the map's slot order), state float32, prompt,
// and the sampling seed when given.
Message observation_message(const eval::Observation& obs, const ObsMap& map,
                            const std::vector<std::string>& camera_names, std::optional<uint64_t> sample_seed);

}  // namespace fibertune::serve
