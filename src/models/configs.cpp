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
  c.vision = SiglipOptions{};   // So400m/14 at 224: width 1152, depth 27, 16 heads, MLP 4304
  c.language = GemmaOptions{};  // gemma_2b
  c.expert = GemmaOptions{.width = 1024,
                          .depth = 18,
                          .heads = 8,
                          .kv_heads = 1,
                          .head_dim = 256,
                          .mlp = 4096,
                          .vocab = 0,
                          .adarms_cond_dim = 1024};  // gemma_300m
  return c;
}

// Small everywhere, but with pi0.5's structure intact: 8 query heads and one KV head (LeRobot and
// openpi hard-code 8 heads in the shared-attention reshape), an expert narrower than the VLM,
// two kinds of norms, a 50-step chunk of 32-wide actions and a hook inside the stack.
Pi05Config tiny() {
  Pi05Config c;
  c.name = "pi05-tiny";
  c.vision = SiglipOptions{.image_size = 64, .patch_size = 16, .width = 32, .depth = 2, .heads = 4, .mlp = 64};
  c.language = GemmaOptions{.width = 64,
                            .depth = 3,
                            .heads = 8,
                            .kv_heads = 1,
                            .head_dim = 8,
                            .mlp = 128,
                            .vocab = 768};  // assets/tokenizer/tiny.model
  c.expert = GemmaOptions{
      .width = 32, .depth = 3, .heads = 8, .kv_heads = 1, .head_dim = 8, .mlp = 64, .vocab = 0, .adarms_cond_dim = 32};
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

// The optional "vision", "language" and "expert" objects of a config: each key replaces one
// dimension of the base config. Ranges bound what a typo could allocate (So400m and Gemma 2B lie
// well inside them); check_dimensions() then checks how the parts fit together.
void read_vision(const nlohmann::json& j, const std::string& where, SiglipOptions& v) {
  check(j.is_object(), where, ": expected an object of SigLIP dimensions, got ", j.dump());
  v.image_size = json::size_field_or(j, "image_size", v.image_size, 4096, where);
  v.patch_size = json::size_field_or(j, "patch_size", v.patch_size, 256, where);
  v.width = json::size_field_or(j, "width", v.width, 16384, where);
  v.depth = json::size_field_or(j, "depth", v.depth, 256, where);
  v.heads = json::size_field_or(j, "heads", v.heads, 256, where);
  v.mlp = json::size_field_or(j, "mlp", v.mlp, 65536, where);
}

void read_gemma(const nlohmann::json& j, const std::string& where, GemmaOptions& g) {
  check(j.is_object(), where, ": expected an object of Gemma dimensions, got ", j.dump());
  g.width = json::size_field_or(j, "width", g.width, 16384, where);
  g.depth = json::size_field_or(j, "depth", g.depth, 256, where);
  g.heads = json::size_field_or(j, "heads", g.heads, 256, where);
  g.kv_heads = json::size_field_or(j, "kv_heads", g.kv_heads, 256, where);
  g.head_dim = json::size_field_or(j, "head_dim", g.head_dim, 1024, where);
  g.mlp = json::size_field_or(j, "mlp", g.mlp, 65536, where);
  if (j.contains("vocab")) g.vocab = json::count_field(j, "vocab", where);  // 0: the expert's
  check(g.vocab <= (int64_t{1} << 22), json::where_in(where, "vocab"), ": is ", g.vocab, ", expected 0..",
        int64_t{1} << 22);
  if (j.contains("adarms_cond_dim")) g.adarms_cond_dim = json::count_field(j, "adarms_cond_dim", where);
}

void read_dimensions(const nlohmann::json& j, const std::string& label, Pi05Config& c) {
  if (j.contains("vision")) read_vision(j["vision"], json::where_in(label, "vision"), c.vision);
  if (j.contains("language")) read_gemma(j["language"], json::where_in(label, "language"), c.language);
  if (j.contains("expert")) read_gemma(j["expert"], json::where_in(label, "expert"), c.expert);
  if (j.contains("name")) c.name = json::string_field(j, "name", label);
}

// How pi0.5's parts fit: the two streams share every attention layer (same depth, heads, KV
// heads and head width; ref: LeRobot PaliGemmaWithExpertModel.forward), the projector maps
// SigLIP's width to the VLM's, the time MLP conditions every expert norm at the expert's width.
void check_dimensions(const Pi05Config& c, const std::string& label) {
  const SiglipOptions& v = c.vision;
  const GemmaOptions &l = c.language, &e = c.expert;
  check(v.image_size % v.patch_size == 0, label, ".vision: image_size ", v.image_size,
        " is not a multiple of patch_size ", v.patch_size);
  check(v.width % v.heads == 0, label, ".vision: width ", v.width, " is not a multiple of heads ", v.heads);
  check(l.vocab > 0, label, ".language.vocab: the VLM needs a token embedding, got 0");
  check(e.vocab == 0, label, ".expert.vocab: the action expert has no token embedding, got ", e.vocab);
  check(e.depth == l.depth && e.heads == l.heads && e.kv_heads == l.kv_heads && e.head_dim == l.head_dim, label,
        ": the expert shares every attention layer with the VLM, so depth, heads, kv_heads and head_dim must "
        "match (language ",
        l.depth, "/", l.heads, "/", l.kv_heads, "/", l.head_dim, ", expert ", e.depth, "/", e.heads, "/", e.kv_heads,
        "/", e.head_dim, ")");
  check(l.heads % l.kv_heads == 0, label, ".language: heads ", l.heads, " is not a multiple of kv_heads ", l.kv_heads);
  check(l.adarms_cond_dim == 0 && e.adarms_cond_dim == e.width, label,
        ": adarms_cond_dim must be 0 for the VLM and the expert's width for the expert (got ", l.adarms_cond_dim,
        " and ", e.adarms_cond_dim, ")");
  check(c.hook_layer < l.depth, label, ".hook_layer: is ", c.hook_layer, ", expected 0..", l.depth - 1,
        " (HF hidden_states index of the prefix)");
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
  read_dimensions(j, label, c);
  // These size buffers before any weight is checked against them, so each has a range (every
  // released pi0 / pi0.5 config lies well inside it: chunk 50, dims 32, prompt 200-250).
  c.chunk_size = json::size_field_or(j, "chunk_size", c.chunk_size, 1024, label);
  c.max_action_dim = json::size_field_or(j, "max_action_dim", c.max_action_dim, 1024, label);
  c.max_state_dim = json::size_field_or(j, "max_state_dim", c.max_state_dim, 1024, label);
  c.tokenizer_max_length = json::size_field_or(j, "tokenizer_max_length", c.tokenizer_max_length, 8192, label);
  c.num_inference_steps = json::size_field_or(j, "num_inference_steps", c.num_inference_steps, 1000, label);
  c.min_period = json::number_field_or(j, "min_period", c.min_period, label);
  c.max_period = json::number_field_or(j, "max_period", c.max_period, label);
  if (j.contains("hook_layer")) c.hook_layer = json::count_field(j, "hook_layer", label);
  c.num_cameras = json::size_field_or(j, "num_cameras", c.num_cameras, 64, label);
  check_dimensions(c, label);
  return c;
}

nlohmann::json pi05_config_to_json(const Pi05Config& c) {
  const auto gemma = [](const GemmaOptions& g) {
    return nlohmann::json{
        {"width", g.width},       {"depth", g.depth}, {"heads", g.heads}, {"kv_heads", g.kv_heads},
        {"head_dim", g.head_dim}, {"mlp", g.mlp},     {"vocab", g.vocab}, {"adarms_cond_dim", g.adarms_cond_dim}};
  };
  const SiglipOptions& v = c.vision;
  // No "fibertune_config": the base is then pi05, and every value below replaces one of its.
  return {{"type", "pi05"},
          {"name", c.name},
          {"vision",
           {{"image_size", v.image_size},
            {"patch_size", v.patch_size},
            {"width", v.width},
            {"depth", v.depth},
            {"heads", v.heads},
            {"mlp", v.mlp}}},
          {"language", gemma(c.language)},
          {"expert", gemma(c.expert)},
          {"tokenizer_max_length", c.tokenizer_max_length},
          {"chunk_size", c.chunk_size},
          {"max_action_dim", c.max_action_dim},
          {"max_state_dim", c.max_state_dim},
          {"num_inference_steps", c.num_inference_steps},
          {"min_period", c.min_period},
          {"max_period", c.max_period},
          {"hook_layer", c.hook_layer},
          {"num_cameras", c.num_cameras}};
}

Pi05Config pi05_config_named_or_file(const std::string& name_or_path) {
  if (name_or_path.ends_with(".json")) return pi05_config_from_json(std::filesystem::path(name_or_path));
  return pi05_config(name_or_path);
}

std::vector<std::string> pi05_config_names() { return {"pi05", "pi05-tiny", "pi05-mini"}; }

}  // namespace fibertune
