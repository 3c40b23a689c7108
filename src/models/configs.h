// Named model variants: the exact shapes of a published checkpoint, and tiny twins that run the
// same code at sizes a CPU trains in milliseconds (tests, the embedded benchmark).
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "models/part_options.h"

namespace fibertune {

struct Pi05Config {
  std::string name;
  SiglipOptions vision;
  GemmaOptions language;  // PaliGemma's Gemma (prefix)
  GemmaOptions expert;    // the action expert (suffix), adaRMS conditioned on the flow time
  int64_t tokenizer_max_length = 200;
  int64_t chunk_size = 50;      // action horizon H
  int64_t max_action_dim = 32;  // actions are zero-padded to this width
  int64_t max_state_dim = 32;
  int64_t num_inference_steps = 10;
  double min_period = 4e-3;  // sin-cos time embedding periods. ref: pi05_lerobot.md 1.7
  double max_period = 4.0;
  int64_t hook_layer = 8;   // FiberTune hook: HF hidden_states[hook_layer] of the prefix
  int64_t num_cameras = 3;  // camera slots the checkpoint was trained with (informational)
};

// "pi05": lerobot/pi05_base (SigLIP So400m/14 at 224, Gemma 2B, Gemma 300M expert).
// "pi05-tiny": the same architecture with small widths and depths, 64 x 64 images (parity tests).
// "pi05-mini": the embedded benchmark's policy (patch 8, a prompt long enough for its state).
// Throws fibertune::Error naming the known variants for any other name.
Pi05Config pi05_config(const std::string& name);
std::vector<std::string> pi05_config_names();

// The config a LeRobot config.json describes. The base is "fibertune_config" when present
// (configs we write), else pi05 for paligemma_variant gemma_2b + action_expert_variant
// gemma_300m (the defaults when absent). Any of these keys then replaces a value of the base:
//   chunk_size, max_action_dim, max_state_dim, tokenizer_max_length, num_inference_steps,
//   min_period, max_period, hook_layer, num_cameras, name,
//   vision   {image_size, patch_size, width, depth, heads, mlp}
//   language {width, depth, heads, kv_heads, head_dim, mlp, vocab}
//   expert   {width, depth, heads, kv_heads, head_dim, mlp, vocab (0), adarms_cond_dim (= width)}
// so that one file can give every dimension of a policy (pi05_config_to_json writes such a
// file). Throws fibertune::Error naming the file and field for another "type", unknown variants,
// a value out of range, or parts that do not fit together (the expert shares the VLM's
// attention layout).
Pi05Config pi05_config_from_json(const std::filesystem::path& config_json);
// The same from parsed JSON; `label` names it in errors. Torch-free (the checkpoint fuzzer runs it).
Pi05Config pi05_config_from_json(const nlohmann::json& config, const std::string& label);

// Every dimension of `config` in the schema above, with "name" and without "fibertune_config";
// pi05_config_from_json reads it back equal.
nlohmann::json pi05_config_to_json(const Pi05Config& config);

// A named config, or the file when the argument ends in ".json" (the `--config` / `--policy`
// arguments of the model subcommands).
Pi05Config pi05_config_named_or_file(const std::string& name_or_path);

}  // namespace fibertune
