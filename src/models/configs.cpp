#include "models/configs.h"

#include "core/error.h"
#include "core/json.h"
#include "core/json_file.h"

namespace fibertune {
namespace {

// ref: pi05_lerobot.md 1.1-1.3 (openpi gemma.py get_config, siglip.py So400m/14)
Pi05Config full() {
  Pi05Config c;
  c.name = "pi05";
  c.vision = SiglipOptions{};  // So400m/14 at 224: width 1152, depth 27, 16 heads, MLP 4304
  c.language = GemmaOptions{};  // gemma_2b
  c.expert = GemmaOptions{.width = 1024, .depth = 18, .heads = 8, .kv_heads = 1, .head_dim = 256,
                          .mlp = 4096, .vocab = 0, .adarms_cond_dim = 1024};  // gemma_300m
  return c;
}

// Small everywhere, but with pi0.5's structure intact: 8 query heads and one KV head (LeRobot and
// openpi hard-code 8 heads in the shared-attention reshape), an expert narrower than the VLM,
// two kinds of norms, a 50-step chunk of 32-wide actions and a hook inside the stack.
Pi05Config tiny() {
  Pi05Config c;
  c.name = "pi05-tiny";
  c.vision = SiglipOptions{.image_size = 64, .patch_size = 16, .width = 32, .depth = 2, .heads = 4, .mlp = 64};
  c.language = GemmaOptions{.width = 64, .depth = 3, .heads = 8, .kv_heads = 1, .head_dim = 8, .mlp = 128,
                            .vocab = 768};  // assets/tokenizer/tiny.model
  c.expert = GemmaOptions{.width = 32, .depth = 3, .heads = 8, .kv_heads = 1, .head_dim = 8, .mlp = 64,
                          .vocab = 0, .adarms_cond_dim = 32};
  c.tokenizer_max_length = 24;
  c.hook_layer = 2;
  c.num_cameras = 2;
  return c;
}

// The embedded benchmark's policy: pi05-tiny with a prompt that holds its state. pi0.5 reads
// the state only as discretised bins in the prompt, one token a digit with the tiny tokenizer;
// padded to pi05-tiny's 32 dimensions that is ~145 tokens, and its 24-token budget kept the task
// and the first joint alone: the policy never saw most of the arm it commanded. Padded to 8,
// "Task: pick up the yellow block and place it in the box, State: 131 97 200 45 160 12 128 128;
// \nAction: " is 50-53 tokens with BOS, within 56. The rest is pi05-tiny's (a 4 x 4 grid of
// 16-pixel patches at 64 x 64 a camera): a patch-8 tower (8 x 8 grid) trained 3-5x slower on 2
// cores without a lower validation loss in the same steps.
Pi05Config mini() {
  Pi05Config c = tiny();
  c.name = "pi05-mini";
  c.tokenizer_max_length = 56;
  c.max_state_dim = 8;
  c.max_action_dim = 8;
  return c;
}

}  // namespace

Pi05Config pi05_config(const std::string& name) {
  if (name == "pi05") return full();
  if (name == "pi05-tiny") return tiny();
  if (name == "pi05-mini") return mini();
  fail("unknown pi0.5 config '", name, "' (known: pi05, pi05-tiny, pi05-mini)");
}

Pi05Config pi05_config_from_json(const std::filesystem::path& config_json) {
  return pi05_config_from_json(read_json_file(config_json), config_json.string());
}

Pi05Config pi05_config_from_json(const nlohmann::json& j, const std::string& label) {
  check(j.is_object(), label, ": the policy config must be a JSON object");
  if (j.contains("type")) {
    check(j["type"].is_string() && j["type"].get<std::string>() == "pi05", label, ": field 'type' is ",
          j["type"].dump(), ", expected \"pi05\"");
  }
  Pi05Config c;
  if (j.contains("fibertune_config")) {
    check(j["fibertune_config"].is_string(), label, ": field 'fibertune_config' must be a string");
    c = pi05_config(j["fibertune_config"].get<std::string>());
  } else {
    const auto variant = [&](const char* key, const char* fallback) {
      if (!j.contains(key)) return std::string(fallback);
      check(j[key].is_string(), label, ": field '", key, "' must be a string");
      return j[key].get<std::string>();
    };
    const auto vlm = variant("paligemma_variant", "gemma_2b");
    const auto expert = variant("action_expert_variant", "gemma_300m");
    check(vlm == "gemma_2b" && expert == "gemma_300m", label, ": paligemma_variant '", vlm,
          "' with action_expert_variant '", expert, "' is not supported (only gemma_2b + gemma_300m)");
    c = pi05_config("pi05");
  }
  // These size buffers before any weight is checked against them, so each has a range (every
  // released pi0 / pi0.5 config lies well inside it: chunk 50, dims 32, prompt 200-250).
  c.chunk_size = json::size_field_or(j, "chunk_size", c.chunk_size, 1024, label);
  c.max_action_dim = json::size_field_or(j, "max_action_dim", c.max_action_dim, 1024, label);
  c.max_state_dim = json::size_field_or(j, "max_state_dim", c.max_state_dim, 1024, label);
  c.tokenizer_max_length = json::size_field_or(j, "tokenizer_max_length", c.tokenizer_max_length, 8192, label);
  c.num_inference_steps = json::size_field_or(j, "num_inference_steps", c.num_inference_steps, 1000, label);
  c.min_period = json::number_field_or(j, "min_period", c.min_period, label);
  c.max_period = json::number_field_or(j, "max_period", c.max_period, label);
  return c;
}

std::vector<std::string> pi05_config_names() { return {"pi05", "pi05-tiny", "pi05-mini"}; }

}  // namespace fibertune
