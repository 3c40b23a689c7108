// fibertune_processor.json (train/checkpoint.h): what turns robot observations into policy inputs
// and policy outputs into robot actions, besides the weights. This is the file's torch-free
// half: every field but the statistics' tensors, and the reader that validates the whole file,
// statistics included, into plain arrays (so that it is fuzzed without LibTorch).
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/json.h"
#include "data/camera_slot.h"
#include "data/norm_mode.h"
#include "models/policy_options.h"

namespace fibertune {

struct ProcessorSettings {
  PolicyOptions policy;             // architecture config name, tokenizer, prompt options
  std::vector<CameraSlot> cameras;  // policy slot -> dataset camera key
  int64_t image_size = 0;
  std::string state_key = "observation.state";
  std::string action_key = "action";
  int64_t state_dim = 0;  // the dataset's widths (before zero padding)
  int64_t action_dim = 0;
  NormMode state_norm = NormMode::kQuantiles;
  NormMode action_norm = NormMode::kQuantiles;
  std::vector<int64_t> delta_action_dims;  // action dimensions predicted as offsets from the state
  double fps = 0;                          // the dataset's control rate
  std::string robot_type;
};

// One feature's statistics as the file holds them: a name of stat_names() -> its values.
using StatsArrays = std::map<std::string, json::NumberArray>;

struct ProcessorFile {
  ProcessorSettings settings;
  StatsArrays state_stats;
  StatsArrays action_stats;  // of the offsets in delta_action_dims (data/delta_actions.h)
};

// {"format": "fibertune_processor", "version": 1, "policy": {...PolicyOptions}, "cameras":
// [{"name", "key"}], ..., "state_norm": "QUANTILES"}: every field but "state_stats" and
// "action_stats", which the caller adds.
nlohmann::json to_json(const ProcessorSettings& settings);
nlohmann::json to_json(const StatsArrays& stats);

// Throws fibertune::Error naming `origin` and the field that is missing or malformed (e.g.
// "FILE.policy: missing field 'dtype'", "FILE.state_stats.q01: expected a number, got string").
ProcessorFile processor_file_from_json(const nlohmann::json& json, const std::string& origin);

}  // namespace fibertune
