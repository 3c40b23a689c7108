#include "train/processor_settings.h"

#include "core/error.h"
#include "data/delta_dims.h"

namespace fibertune {
namespace {

using Json = nlohmann::json;

constexpr int kProcessorVersion = 1;
constexpr const char* kProcessorFormat = "fibertune_processor";

NormMode norm_mode_field(const Json& object, const char* key, const std::string& where) {
  const auto name = json::string_field(object, key, where);
  try {
    return parse_norm_mode(name);
  } catch (const Error& e) {
    fail(json::where_in(where, key), ": ", e.what());
  }
}

PolicyOptions policy_options_from_json(const Json& policy, const std::string& where) {
  PolicyOptions o;
  o.name = json::string_field(policy, "name", where);
  o.pretrained = json::string_field(policy, "pretrained", where);
  o.init_seed = json::u64_field(policy, "init_seed", where);
  o.tokenizer = json::string_field(policy, "tokenizer", where);
  o.dtype = json::string_field(policy, "dtype", where);
  o.freeze_vision_encoder = json::bool_field(policy, "freeze_vision_encoder", where);
  o.train_expert_only = json::bool_field(policy, "train_expert_only", where);
  o.gradient_checkpointing = json::bool_field(policy, "gradient_checkpointing", where);
  o.discrete_state = json::bool_field(policy, "discrete_state", where);
  return o;
}

StatsArrays stats_from_json(const Json& json, const std::string& where) {
  check(json.is_object(), where, ": expected an object of statistics, got ", json.type_name());
  StatsArrays stats;
  for (const auto& name : stat_names()) {
    if (const auto it = json.find(name); it != json.end()) stats[name] = json::number_array(*it, where + "." + name);
  }
  return stats;
}

}  // namespace

Json to_json(const ProcessorSettings& p) {
  const auto& o = p.policy;
  Json cameras = Json::array();
  for (const auto& c : p.cameras) cameras.push_back({{"name", c.name}, {"key", c.key}});
  return {{"format", kProcessorFormat},
          {"version", kProcessorVersion},
          {"policy",
           {{"name", o.name},
            {"pretrained", o.pretrained.string()},
            {"init_seed", o.init_seed},
            {"tokenizer", o.tokenizer.string()},
            {"dtype", o.dtype},
            {"freeze_vision_encoder", o.freeze_vision_encoder},
            {"train_expert_only", o.train_expert_only},
            {"gradient_checkpointing", o.gradient_checkpointing},
            {"discrete_state", o.discrete_state}}},
          {"cameras", cameras},
          {"image_size", p.image_size},
          {"state_key", p.state_key},
          {"action_key", p.action_key},
          {"state_dim", p.state_dim},
          {"action_dim", p.action_dim},
          {"state_norm", std::string(norm_mode_name(p.state_norm))},
          {"action_norm", std::string(norm_mode_name(p.action_norm))},
          {"delta_action_dims", p.delta_action_dims},
          {"fps", p.fps},
          {"robot_type", p.robot_type}};
}

Json to_json(const StatsArrays& stats) {
  Json out = Json::object();
  for (const auto& [name, values] : stats) out[name] = json::to_json(values);
  return out;
}

ProcessorFile processor_file_from_json(const Json& json, const std::string& origin) {
  check(json.is_object(), origin, ": expected a JSON object, got ", json.type_name());
  const auto format = json::string_field(json, "format", origin);
  check(format == kProcessorFormat, origin, ".format: expected '", kProcessorFormat, "', got '", format, "'");
  const auto version = json::count_field(json, "version", origin);
  check(version == kProcessorVersion, origin, ".version: this build reads version ", kProcessorVersion,
        ", the file has ", version);
  ProcessorFile file;
  ProcessorSettings& p = file.settings;
  p.policy = policy_options_from_json(json::field(json, "policy", origin), origin + ".policy");
  const auto& cameras = json::field(json, "cameras", origin);
  check(cameras.is_array(), origin, ".cameras: expected a list, got ", cameras.type_name());
  for (size_t i = 0; i < cameras.size(); ++i) {
    const auto where = origin + ".cameras[" + std::to_string(i) + "]";
    p.cameras.push_back({json::string_field(cameras[i], "name", where), json::string_field(cameras[i], "key", where)});
  }
  p.image_size = json::count_field(json, "image_size", origin);
  p.state_key = json::string_field(json, "state_key", origin);
  p.action_key = json::string_field(json, "action_key", origin);
  p.state_dim = json::count_field(json, "state_dim", origin);
  p.action_dim = json::count_field(json, "action_dim", origin);
  p.state_norm = norm_mode_field(json, "state_norm", origin);
  p.action_norm = norm_mode_field(json, "action_norm", origin);
  file.state_stats = stats_from_json(json::field(json, "state_stats", origin), origin + ".state_stats");
  file.action_stats = stats_from_json(json::field(json, "action_stats", origin), origin + ".action_stats");
  // Absent in files written before offsets existed: absolute actions.
  if (const auto dims = json.find("delta_action_dims"); dims != json.end()) {
    check(dims->is_array(), origin, ".delta_action_dims: expected a list of integers, got ", dims->type_name());
    for (const auto& d : *dims) {
      check(d.is_number_integer(), origin, ".delta_action_dims: expected integers, got ", d.dump());
      p.delta_action_dims.push_back(d.get<int64_t>());
    }
    check_delta_dims(p.delta_action_dims, p.action_dim, p.state_dim, origin + ".delta_action_dims");
  }
  p.fps = json::number_field(json, "fps", origin);
  p.robot_type = json::string_field(json, "robot_type", origin);
  return file;
}

}  // namespace fibertune
