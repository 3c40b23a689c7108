// A run's position and bookkeeping at a checkpoint (training_state/training_step.json of
// train/checkpoint.h). Torch-free, so that the reader is fuzzed without LibTorch.
#pragma once

#include <cstdint>
#include <string>

#include <nlohmann/json.hpp>

#include "data/loader_state.h"

namespace fibertune {

struct TrainingProgress {
  int64_t step = 0;          // optimiser steps completed
  LoaderState loader;        // where the data stream resumes
  int64_t samples_seen = 0;  // global samples consumed
  uint64_t seed = 0;         // the run seed (flow noise streams derive from it)
  // The hash of every batch of steps 0 .. step-1, chained (16 hex digits; data/batch_hash.h),
  // so that a resumed run continues metrics.jsonl's batch_chain. Empty in older checkpoints:
  // the chain then restarts at the resumed step.
  std::string batch_chain;
  nlohmann::json metrics;  // the last logged metrics (informational)
};

nlohmann::json to_json(const TrainingProgress& progress);
// Throws fibertune::Error naming `origin` (the file) and the field.
TrainingProgress training_progress_from_json(const nlohmann::json& json, const std::string& origin);

}  // namespace fibertune
