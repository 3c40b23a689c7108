// The loader's position in its data stream, saved in a checkpoint (train/training_progress.h)
// so that a resumed run reads exactly the batches it would have read. Torch-free.
#pragma once

#include <cstdint>
#include <string>

#include <nlohmann/json.hpp>

namespace fibertune {

struct LoaderState {
  uint64_t seed = 0;
  int64_t epoch = 0;
  int64_t batch_in_epoch = 0;  // the batch next() returns next
  // What the position is relative to; a resumed loader checks them so that a changed dataset,
  // split or batch size fails loudly instead of silently yielding other data. batch_size is the
  // global batch (batch_size x world_size), so a run may resume on another device count.
  int64_t batch_size = 0;
  int64_t epoch_frames = 0;

  bool operator==(const LoaderState&) const = default;
};

nlohmann::json to_json(const LoaderState& state);
// Throws fibertune::Error naming `where` and the field that is missing, of the wrong type or
// negative ("FILE.loader: missing field 'epoch'").
LoaderState loader_state_from_json(const nlohmann::json& json, const std::string& where = "loader state");

}  // namespace fibertune
