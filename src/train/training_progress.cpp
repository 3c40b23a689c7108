#include "train/training_progress.h"

#include "core/error.h"
#include "core/json.h"

namespace fibertune {

nlohmann::json to_json(const TrainingProgress& progress) {
  // `step` first-level, as LeRobot's training_step.json has it.
  return {{"step", progress.step},
          {"loader", to_json(progress.loader)},
          {"samples_seen", progress.samples_seen},
          {"seed", progress.seed},
          {"batch_chain", progress.batch_chain},
          {"metrics", progress.metrics.is_null() ? nlohmann::json::object() : progress.metrics}};
}

TrainingProgress training_progress_from_json(const nlohmann::json& json, const std::string& origin) {
  check(json.is_object(), origin, ": expected a JSON object, got ", json.type_name());
  TrainingProgress p;
  p.step = json::count_field(json, "step", origin);
  p.loader = loader_state_from_json(json::field(json, "loader", origin), json::where_in(origin, "loader"));
  p.samples_seen = json::count_field(json, "samples_seen", origin);
  p.seed = json::u64_field(json, "seed", origin);
  if (const auto chain = json.find("batch_chain"); chain != json.end()) {
    check(chain->is_string() && (chain->get<std::string>().empty() ||
                                 chain->get<std::string>().find_first_not_of("0123456789abcdef") == std::string::npos),
          origin, ": batch_chain must be a string of hex digits");
    p.batch_chain = chain->get<std::string>();
    check(p.batch_chain.size() <= 16, origin, ": batch_chain must hold at most 16 hex digits");
  }
  const auto it = json.find("metrics");
  p.metrics = it == json.end() ? nlohmann::json::object() : *it;
  return p;
}

}  // namespace fibertune
