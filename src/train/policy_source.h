// Every form of policy a command that runs one accepts (eval, serve, export):
//
//   - a training run, its checkpoints/, a step directory or its pretrained_model/ (checkpoint.h);
//   - a policy folder as `fibertune export` writes and assets/ ships (config.json,
//     model.safetensors and fibertune_processor.json side by side);
//   - a LeRobot policy folder as the hub ships one (lerobot/pi05_base: config.json and
//     model.safetensors, no fibertune_processor.json). What the processor would say is read
//     from config.json (ref: lerobot configs/policies.py PreTrainedConfig: input_features,
//     output_features, normalization_mapping; policies/pi05/configuration_pi05.py) and from the
//     statistics of the dataset the policy was trained on, given separately (its
//     meta/stats.json), with the tokenizer (PaliGemma's tokenizer.model for the full pi05).
//
// Cameras follow config.json's VISUAL input features in the file's order (LeRobot's
// image_features order); the state and action widths are the statistics' (LeRobot pads both to
// max_state_dim / max_action_dim itself); actions are absolute (no offsets).
#pragma once

#include <filesystem>

#include "train/checkpoint.h"

namespace fibertune {

struct PolicySources {
  std::filesystem::path stats;      // a LeRobot folder's dataset statistics (meta/stats.json)
  std::filesystem::path tokenizer;  // empty: the folder's own, or the tiny one for tiny configs
};

// Whether `path` is a LeRobot policy folder without our processor file.
bool is_lerobot_policy_folder(const std::filesystem::path& path);

// The processor of a LeRobot policy folder. Throws fibertune::Error naming the file and field
// when config.json lacks the features, a normalisation mode is unknown, or the statistics lack
// the state or action feature.
PolicyProcessor lerobot_policy_processor(const std::filesystem::path& folder, const PolicySources& sources);

// read_checkpoint(path, false) for the first two forms; for a LeRobot folder (which needs
// sources.stats; the error says so) its processor as above, dir and pretrained_model the
// folder. A given sources.tokenizer replaces the processor's.
CheckpointRead read_policy(const std::filesystem::path& path, const PolicySources& sources = {});

// The folder holding the weights and config.json of any of the forms above (train
// --policy.pretrained): the folder itself when it has config.json, else the checkpoint's
// pretrained_model/. Throws fibertune::Error as resolve_checkpoint does.
std::filesystem::path policy_weights_folder(const std::filesystem::path& path);

}  // namespace fibertune
