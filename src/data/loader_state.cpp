#include "data/loader_state.h"

#include "core/json.h"

namespace fibertune {

nlohmann::json to_json(const LoaderState& state) {
  return {{"seed", state.seed},
          {"epoch", state.epoch},
          {"batch_in_epoch", state.batch_in_epoch},
          {"batch_size", state.batch_size},
          {"epoch_frames", state.epoch_frames}};
}

LoaderState loader_state_from_json(const nlohmann::json& json, const std::string& where) {
  LoaderState state;
  state.seed = json::u64_field(json, "seed", where);
  state.epoch = json::count_field(json, "epoch", where);
  state.batch_in_epoch = json::count_field(json, "batch_in_epoch", where);
  state.batch_size = json::count_field(json, "batch_size", where);
  state.epoch_frames = json::count_field(json, "epoch_frames", where);
  return state;
}

}  // namespace fibertune
