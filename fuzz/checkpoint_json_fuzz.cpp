// libFuzzer harness for the JSON files of a checkpoint, read by their torch-free readers over
// the bounded JSON parser (src/core/json_file.cpp): the input is parsed once and read as
// training_state/training_step.json (train/training_progress.cpp), as
// pretrained_model/fibertune_processor.json (train/processor_settings.cpp, statistics
// included) and as pretrained_model/config.json (models/configs.cpp). Every input must be read
// or refused with fibertune::Error; a crash, a sanitizer report, an escaping exception or an
// allocation past -rss_limit_mb is a bug. Invariants: whatever is read writes back to JSON that
// reads again to the same values, and a config's buffer sizes lie within their bounds. Seeds
// (fuzz/checkpoint_json_seeds) are the three files of the shipped base policy and a run.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string_view>

#include "core/error.h"
#include "core/json_file.h"
#include "models/configs.h"
#include "train/processor_settings.h"
#include "train/training_progress.h"

namespace {

using fibertune::Error;
using Json = nlohmann::json;

void require(bool invariant) {
  if (!invariant) std::abort();
}

void training_progress(const Json& json) {
  fibertune::TrainingProgress p;
  try {
    p = fibertune::training_progress_from_json(json, "training_step.json");
  } catch (const Error&) {
    return;
  }
  const auto again = fibertune::training_progress_from_json(to_json(p), "written");
  require(again.step == p.step && again.loader == p.loader && again.samples_seen == p.samples_seen &&
          again.seed == p.seed && again.batch_chain == p.batch_chain);
}

Json written(const fibertune::ProcessorFile& file) {
  Json json = fibertune::to_json(file.settings);
  json["state_stats"] = fibertune::to_json(file.state_stats);
  json["action_stats"] = fibertune::to_json(file.action_stats);
  return json;
}

void processor(const Json& json) {
  fibertune::ProcessorFile file;
  try {
    file = fibertune::processor_file_from_json(json, "fibertune_processor.json");
  } catch (const Error&) {
    return;
  }
  const Json first = written(file);
  require(written(fibertune::processor_file_from_json(first, "written")) == first);
}

void policy_config(const Json& json) {
  try {
    const auto c = fibertune::pi05_config_from_json(json, "config.json");
    require(c.chunk_size >= 1 && c.chunk_size <= 1024 && c.max_action_dim >= 1 && c.max_action_dim <= 1024 &&
            c.max_state_dim >= 1 && c.max_state_dim <= 1024 && c.tokenizer_max_length <= 8192);
  } catch (const Error&) {}
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  Json json;
  try {
    json = fibertune::parse_json(std::string_view(reinterpret_cast<const char*>(data), size), "input");
  } catch (const Error&) {
    return 0;
  }
  training_progress(json);
  processor(json);
  policy_config(json);
  return 0;
}
