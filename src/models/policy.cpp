// make_policy: the named configs as PolicyModels.
#include "models/policy.h"

#include <algorithm>

#include "core/assets.h"
#include "core/error.h"
#include "core/log.h"
#include "models/configs.h"
#include "models/pi05_policy.h"
#include "models/pi05_weights.h"
#include "models/seeded_init.h"

namespace fibertune {
namespace {

std::string known_policies() {
  std::string out;
  for (const auto& name : pi05_config_names()) out += (out.empty() ? "" : ", ") + name;
  return out;
}

torch::ScalarType policy_dtype(const std::string& dtype) {
  if (dtype == "float32") return torch::kFloat;
  if (dtype == "bfloat16") return torch::kBFloat16;
  fail("policy.dtype '", dtype, "' is not supported (known: float32, bfloat16)");
}

// The shipped tiny tokenizer's piece count (assets/tokenizer/README.md): the configs whose token
// embedding has this many rows take it when policy.tokenizer is empty.
constexpr int64_t kTinyTokenizerPieces = 768;

Tokenizer pi05_tokenizer(const PolicyOptions& options) {
  if (!options.tokenizer.empty()) return Tokenizer::load(options.tokenizer);
  check(pi05_config(options.name).language.vocab == kTinyTokenizerPieces, "policy.tokenizer: ", options.name,
        " needs PaliGemma's SentencePiece tokenizer (tokenizer.model of google/paligemma-3b-pt-224, "
        "257,152 pieces); set policy.tokenizer to its path (the shipped tiny tokenizer only fits the "
        "small configs: pi05-tiny, pi05-mini)");
  return Tokenizer::load(asset_path("tokenizer/tiny.model"));
}

// The model in `dtype`, random or loaded. Loading happens after set_precision so that each
// checkpoint tensor is converted once, straight to its parameter's dtype: LeRobot's float32
// modules of a mixed-precision checkpoint then stay bit-exact (set_precision on a loaded float32
// model would round them through bfloat16 on the way).
Pi05 pi05_model(const PolicyOptions& options, torch::ScalarType dtype) {
  // Random initialisation is a function of init_seed alone (models/seeded_init.h); a pretrained
  // model is seeded too, so building it leaves the caller's stream alone.
  const auto build = [&](const Pi05Config& config) {
    const SeededDefaultGenerator seeded(options.init_seed);
    Pi05 model(config);
    model->set_precision(dtype);
    return model;
  };
  if (options.pretrained.empty()) return build(pi05_config(options.name));
  const auto& dir = options.pretrained;
  check(std::filesystem::is_directory(dir), "policy.pretrained: ", dir.string(),
        " is not a directory (expected a LeRobot policy folder with config.json and model.safetensors)");
  // The variant is checked before the (possibly multi-GB) weights are read.
  const auto config = pi05_config_from_json(dir / "config.json");
  check(config.name == options.name, (dir / "config.json").string(), ": a ", config.name,
        " checkpoint, but policy.name is ", options.name);
  auto model = build(config);
  const auto report = load_pi05_weights(*model, dir);
  log_info("policy: loaded ", config.name, " from ", dir.string(), " (", report.source_dtype, ", ",
           report.ignored.size(), " tensors ignored)");
  for (const auto& name : report.ignored) log_debug("policy: ignored ", name);
  return model;
}

}  // namespace

std::unique_ptr<PolicyModel> make_policy(const PolicyOptions& options) {
  const auto names = pi05_config_names();
  check(std::find(names.begin(), names.end(), options.name) != names.end(), "policy.name: unknown policy '",
        options.name, "' (known: ", known_policies(), ")");
  const auto dtype = policy_dtype(options.dtype);
  // The tokenizer first: a missing file should not wait for the weights to load.
  auto tokenizer = pi05_tokenizer(options);
  auto model = pi05_model(options, dtype);
  model->set_frozen(options.freeze_vision_encoder, options.train_expert_only);
  model->gradient_checkpointing = options.gradient_checkpointing;
  return std::make_unique<Pi05Policy>(std::move(model), std::move(tokenizer), options.discrete_state);
}

}  // namespace fibertune
