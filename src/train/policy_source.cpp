#include "train/policy_source.h"

#include <string>

#include "core/error.h"
#include "core/json_file.h"
#include "core/log.h"
#include "data/stats.h"
#include "models/pi05_weights.h"

namespace fibertune {
namespace {

namespace fs = std::filesystem;
using Ordered = nlohmann::ordered_json;

// config.json in the file's key order (the camera order), within the JSON limits.
Ordered read_ordered(const fs::path& path) {
  const std::string text = read_bounded_file(path, limits().json_max_bytes);
  parse_json(text, path.string());  // the limits and the syntax, before the ordered parse
  return Ordered::parse(text);
}

NormMode mode_of(const Ordered& config, const char* type, const std::string& label) {
  if (!config.contains("normalization_mapping")) return NormMode::kQuantiles;  // pi05's default
  const auto& m = config["normalization_mapping"];
  check(m.is_object(), label, ": 'normalization_mapping' must be an object");
  if (!m.contains(type)) return NormMode::kQuantiles;
  check(m[type].is_string(), label, ": normalization_mapping.", type, " must be a string");
  try {
    return parse_norm_mode(m[type].get<std::string>());
  } catch (const Error& e) {
    fail(label, ": normalization_mapping.", type, ": ", e.what());
  }
}

// The one feature of `type` in `features` (input_features or output_features), or `fallback`.
std::string feature_of(const Ordered& config, const char* features, const char* type, const std::string& fallback,
                       const std::string& label) {
  if (!config.contains(features)) return fallback;
  check(config[features].is_object(), label, ": '", features, "' must be an object");
  for (const auto& [key, f] : config[features].items())
    if (f.is_object() && f.value("type", "") == type) return key;
  return fallback;
}

const FeatureStats& stats_of(const StatsTable& table, const std::string& key, const fs::path& file) {
  const auto it = table.find(key);
  check(it != table.end(), file.string(), ": no statistics for '", key, "', which the policy reads");
  return it->second;
}

int64_t width_of(const FeatureStats& s, NormMode mode, const std::string& key, const fs::path& file) {
  const auto& t = mode == NormMode::kMeanStd ? s.mean : mode == NormMode::kMinMax ? s.min : s.q01;
  check(t.defined() && t.dim() == 1 && t.numel() >= 1, file.string(), ": '", key, "' has no ",
        mode == NormMode::kMeanStd  ? "mean"
        : mode == NormMode::kMinMax ? "min"
                                    : "q01",
        " vector for its normalisation ", norm_mode_name(mode));
  return t.numel();
}

}  // namespace

bool is_lerobot_policy_folder(const fs::path& path) {
  return fs::is_regular_file(path / "config.json") && fs::is_regular_file(path / "model.safetensors") &&
         !is_policy_folder(path);
}

PolicyProcessor lerobot_policy_processor(const fs::path& folder, const PolicySources& sources) {
  const auto config_path = folder / "config.json";
  const std::string label = config_path.string();
  const Ordered config = read_ordered(config_path);
  const Pi05Config architecture = pi05_config_from_json(config_path);  // checks type "pi05"

  PolicyProcessor p;
  p.policy.name = architecture.name;
  p.policy.pretrained = folder;
  p.policy.tokenizer = sources.tokenizer;
  const std::string dtype = config.value("dtype", "float32");
  p.policy.dtype = dtype == "bfloat16" ? "bfloat16" : "float32";
  p.image_size = architecture.vision.image_size;

  check(config.contains("input_features") && config["input_features"].is_object(), label,
        ": a LeRobot policy config needs 'input_features' (its cameras and state)");
  for (const auto& [key, f] : config["input_features"].items()) {
    if (f.is_object() && f.value("type", "") == "VISUAL") p.cameras.push_back({key, key});  // the trainer's naming
  }
  check(!p.cameras.empty(), label, ": 'input_features' lists no VISUAL feature (no camera)");
  p.state_key = feature_of(config, "input_features", "STATE", "observation.state", label);
  p.action_key = feature_of(config, "output_features", "ACTION", "action", label);
  p.state_norm = mode_of(config, "STATE", label);
  p.action_norm = mode_of(config, "ACTION", label);

  check(!sources.stats.empty(), folder.string(), ": a LeRobot policy folder without fibertune_processor.json; give ",
        "the statistics of the dataset it was trained on (--stats DATASET/meta/stats.json)");
  const StatsTable table = read_stats_json(sources.stats);
  p.state_stats = stats_of(table, p.state_key, sources.stats);
  p.action_stats = stats_of(table, p.action_key, sources.stats);
  p.state_dim = width_of(p.state_stats, p.state_norm, p.state_key, sources.stats);
  p.action_dim = width_of(p.action_stats, p.action_norm, p.action_key, sources.stats);
  check(p.state_dim <= architecture.max_state_dim && p.action_dim <= architecture.max_action_dim,
        sources.stats.string(), ": state / action widths ", p.state_dim, " / ", p.action_dim,
        " exceed the policy's max_state_dim / ", "max_action_dim ", architecture.max_state_dim, " / ",
        architecture.max_action_dim);
  return p;
}

CheckpointRead read_policy(const fs::path& path, const PolicySources& sources) {
  CheckpointRead read;
  if (is_lerobot_policy_folder(path)) {
    read.dir = read.pretrained_model = fs::canonical(path);
    read.processor = lerobot_policy_processor(read.dir, sources);
    log_info("policy: ", read.dir.string(), " is a LeRobot policy folder; cameras, widths and normalisation from ",
             "its config.json and ", sources.stats.string());
  } else {
    read = read_checkpoint(path, /*training_state=*/false);
    check(sources.stats.empty(), "--stats is for a LeRobot policy folder; ", read.dir.string(),
          " carries its own statistics (fibertune_processor.json)");
  }
  if (!sources.tokenizer.empty()) read.processor.policy.tokenizer = sources.tokenizer;
  return read;
}

fs::path policy_weights_folder(const fs::path& path) {
  check(fs::exists(path), "policy.pretrained: ", path.string(), " does not exist (expected a policy folder with ",
        "config.json and model.safetensors, or a training run or checkpoint)");
  if (fs::is_regular_file(path / "config.json")) return path;
  return resolve_checkpoint(path) / "pretrained_model";
}

}  // namespace fibertune
