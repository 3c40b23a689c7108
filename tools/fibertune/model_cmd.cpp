// `fibertune model ...`: checkpoints. `inspect` lists a safetensors checkpoint's tensors (one
// file or shards behind model.safetensors.index.json) and names its architecture from
// characteristic tensor names; `bench-teacher` times the RADIO teacher's encode.
#include <algorithm>
#include <cctype>
#include <cmath>
#include <map>
#include <set>
#include <string>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "bench/radio_bench.h"
#include "commands.h"
#include "core/error.h"
#include "core/shape_text.h"
#include "io/safetensors.h"
#include "models/radio.h"

namespace fibertune::cli {
namespace {

using Json = nlohmann::ordered_json;
namespace st = safetensors;

struct InspectSettings {
  std::string path;
  std::string filter;
  bool json = false;
  bool summary = false;
};

struct Architecture {
  std::string name = "unknown";
  Json details = Json::object();
};

const std::vector<int64_t>* shape_of(const st::Checkpoint& c, const std::string& name) {
  const auto ref = c.find(name);
  return ref ? &ref.info->shape : nullptr;
}

// The number of distinct N in names matching `prefix` N `.` (layer counts).
int64_t count_layers(const std::vector<std::string>& names, const std::string& prefix) {
  std::set<std::string> seen;
  for (const auto& n : names) {
    if (!n.starts_with(prefix)) continue;
    const auto rest = n.substr(prefix.size());
    const auto dot = rest.find('.');
    if (dot != std::string::npos && dot > 0 && std::all_of(rest.begin(), rest.begin() + dot, [](char ch) {
          return std::isdigit(static_cast<unsigned char>(ch));
        }))
      seen.insert(rest.substr(0, dot));
  }
  return static_cast<int64_t>(seen.size());
}

// RADIO (HF or torch hub layout): its ViT's sizes, read from tensor shapes.
bool detect_radio(const st::Checkpoint& c, Architecture& arch) {
  RadioLayout layout;
  try {
    layout = detect_radio_layout(c);
  } catch (const Error&) {
    return false;
  }
  const std::string m = layout == RadioLayout::kHuggingFace ? "radio_model.model." : "base_model.";
  arch.name = "radio";
  arch.details["layout"] = layout == RadioLayout::kHuggingFace ? "huggingface" : "torch-hub";
  arch.details["depth"] = count_layers(c.names(), m + "blocks.");
  if (const auto* s = shape_of(c, m + "patch_generator.embedder.weight"); s && s->size() == 2) {
    arch.details["width"] = (*s)[0];
    arch.details["patch_size"] = static_cast<int64_t>(std::lround(std::sqrt((*s)[1] / 3.0)));
  }
  if (const auto* s = shape_of(c, m + "patch_generator.pos_embed"); s && s->size() == 3)
    arch.details["position_grid"] = static_cast<int64_t>(std::lround(std::sqrt(double((*s)[1]))));
  if (const auto* s = shape_of(c, m + "patch_generator.cls_token.token"); s && !s->empty())
    arch.details["prefix_tokens"] = (*s)[0];
  for (const char* variant : {"radio-l", "radio-tiny"}) {
    const auto o = radio_options(variant);
    if (arch.details.value("width", int64_t{0}) == o.width && arch.details.value("depth", int64_t{0}) == o.depth &&
        arch.details.value("patch_size", int64_t{0}) == o.patch_size &&
        arch.details.value("position_grid", int64_t{0}) == o.pos_grid &&
        arch.details.value("prefix_tokens", int64_t{0}) == o.num_prefix_tokens())
      arch.details["variant"] = variant;
  }
  return true;
}

// pi0.5 (openpi PyTorch / LeRobot names, with or without LeRobot's `model.` prefix): the
// PaliGemma backbone with the Gemma action expert and pi0.5's adaRMS time conditioning
// (`time_mlp_*`, `gemma_expert ... layernorm.dense`); pi0 has `state_proj` instead.
bool detect_pi05(const st::Checkpoint& c, Architecture& arch) {
  const auto names = c.names();
  std::string p;
  for (const std::string prefix : {"", "model."}) {
    if (std::any_of(names.begin(), names.end(),
                    [&](const std::string& n) { return n.starts_with(prefix + "paligemma_with_expert.paligemma."); })) {
      p = prefix;
      break;
    }
    if (prefix == "model.") return false;
  }
  const bool time_mlp = shape_of(c, p + "time_mlp_in.weight") != nullptr;
  const bool ada_rms = std::any_of(names.begin(), names.end(), [&](const std::string& n) {
    return n.starts_with(p + "paligemma_with_expert.gemma_expert.model.layers.") &&
           n.find("layernorm.dense.weight") != std::string::npos;
  });
  if (!time_mlp && !ada_rms) {
    arch.details["note"] = shape_of(c, p + "state_proj.weight") ? "pi0-style names (state_proj), not pi0.5"
                                                                : "paligemma_with_expert without pi0.5's time MLP";
    return false;
  }
  arch.name = "pi05";
  const std::string pg = p + "paligemma_with_expert.paligemma.model.";
  const std::string ex = p + "paligemma_with_expert.gemma_expert.model.";
  arch.details["prefix"] = p;
  arch.details["vision_layers"] = count_layers(names, pg + "vision_tower.vision_model.encoder.layers.");
  arch.details["language_layers"] = count_layers(names, pg + "language_model.layers.");
  arch.details["expert_layers"] = count_layers(names, ex + "layers.");
  if (const auto* s = shape_of(c, pg + "vision_tower.vision_model.embeddings.patch_embedding.weight");
      s && s->size() == 4)
    arch.details["vision_width"] = (*s)[0];
  if (const auto* s = shape_of(c, pg + "language_model.layers.0.self_attn.q_proj.weight"); s && s->size() == 2)
    arch.details["language_width"] = (*s)[1];
  if (const auto* s = shape_of(c, ex + "layers.0.self_attn.q_proj.weight"); s && s->size() == 2)
    arch.details["expert_width"] = (*s)[1];
  if (const auto* s = shape_of(c, p + "action_in_proj.weight"); s && s->size() == 2)
    arch.details["action_dim"] = (*s)[1];
  for (const auto& head : std::vector<std::string>{p + "paligemma_with_expert.paligemma.lm_head.weight",
                                                   pg + "language_model.embed_tokens.weight"})
    if (const auto* s = shape_of(c, head); s && s->size() == 2) {
      arch.details["vocab"] = (*s)[0];
      break;
    }
  return true;
}

Architecture detect_architecture(const st::Checkpoint& c) {
  Architecture arch;
  if (detect_radio(c, arch)) return arch;
  Architecture pi;
  if (detect_pi05(c, pi)) return pi;
  arch.details = pi.details;  // a note on a near miss, if any
  return arch;
}

std::string count_text(int64_t n) {
  std::string digits = std::to_string(n), out;
  for (size_t i = 0; i < digits.size(); ++i) {
    if (i && (digits.size() - i) % 3 == 0) out += ',';
    out += digits[i];
  }
  return out;
}

void run_inspect(const InspectSettings& s) {
  const auto c = st::Checkpoint::open(s.path);
  const auto arch = detect_architecture(c);
  std::map<std::string, size_t> file_of;  // tensor -> shard index
  for (size_t f = 0; f < c.files().size(); ++f)
    for (const auto& info : c.files()[f].tensors()) file_of[info.name] = f;

  int64_t params = 0, bytes = 0, shown = 0;
  std::map<std::string, int64_t> by_dtype;  // dtype -> elements
  Json tensors = Json::array();
  const auto names = c.names();
  for (const auto& name : names) {
    const auto& info = *c.at(name).info;
    params += info.numel();
    bytes += static_cast<int64_t>(info.byte_size());
    by_dtype[std::string(st::dtype_name(info.dtype))] += info.numel();
    if (!s.filter.empty() && name.find(s.filter) == std::string::npos) continue;
    ++shown;
    if (s.summary) continue;
    Json t = {{"name", name}, {"dtype", st::dtype_name(info.dtype)}, {"shape", info.shape}, {"numel", info.numel()}};
    if (c.files().size() > 1) t["file"] = c.files()[file_of.at(name)].path().filename().string();
    tensors.push_back(std::move(t));
  }

  if (s.json) {
    Json j = {{"path", c.path().string()},
              {"files", c.files().size()},
              {"architecture", arch.name},
              {"details", arch.details},
              {"tensors_total", names.size()},
              {"parameters", params},
              {"bytes", bytes},
              {"dtypes", by_dtype}};
    if (!s.summary) j["tensors"] = tensors;
    fmt::print("{}\n", j.dump(2));
    return;
  }
  fmt::print("{}: {} tensors in {} file{}, {} parameters, {} bytes\n", c.path().string(), names.size(),
             c.files().size(), c.files().size() == 1 ? "" : "s", count_text(params), count_text(bytes));
  std::string dtypes;
  for (const auto& [dtype, n] : by_dtype) dtypes += (dtypes.empty() ? "" : ", ") + dtype + " " + count_text(n);
  fmt::print("dtypes: {}\n", dtypes);
  std::string details;
  for (const auto& [key, value] : arch.details.items())
    details +=
        (details.empty() ? " (" : ", ") + key + " " + (value.is_string() ? value.get<std::string>() : value.dump());
  if (!details.empty()) details += ")";
  fmt::print("architecture: {}{}\n", arch.name, details);
  if (s.summary) return;
  size_t width = 4;
  for (const auto& t : tensors) width = std::max(width, t["name"].get<std::string>().size());
  fmt::print("\n{:<{}}  {:<5}  {:<22} {:>14}{}\n", "name", width, "dtype", "shape", "numel",
             c.files().size() > 1 ? "  file" : "");
  for (const auto& t : tensors)
    fmt::print("{:<{}}  {:<5}  {:<22} {:>14}{}{}\n", t["name"].get<std::string>(), width, t["dtype"].get<std::string>(),
               shape_text(t["shape"].get<std::vector<int64_t>>()), count_text(t["numel"].get<int64_t>()),
               t.contains("file") ? "  " : "", t.contains("file") ? t["file"].get<std::string>() : "");
  if (!s.filter.empty())
    fmt::print("({} of {} tensors match '{}')\n", static_cast<long long>(shown), names.size(), s.filter);
}

}  // namespace

void register_model(CLI::App& app, Action& action) {
  auto* model = app.add_subcommand(
      "model", "Inspect checkpoints, print configs, time the policy and the teacher, dump parity cases");
  model->require_subcommand(1);

  static InspectSettings inspect;
  auto* i = model->add_subcommand(
      "inspect", "List a safetensors checkpoint's tensors (dtype, shape), its parameter count and its architecture");
  i->add_option("file", inspect.path, "A .safetensors file, a model.safetensors.index.json, or a folder holding either")
      ->required();
  i->add_option("--filter", inspect.filter, "Only list tensors whose name contains this text");
  i->add_flag("--summary", inspect.summary, "Print the totals and the architecture only");
  i->add_flag("--json", inspect.json, "Print one JSON object instead of a table");
  i->callback([&action] { action = [] { run_inspect(inspect); }; });

  static RadioBenchOptions bench;
  auto* b = model->add_subcommand("bench-teacher", "Time the RADIO teacher's encode per variant (random weights)");
  b->add_option("--variants", bench.variants, "Variants to run: radio-tiny, radio-l")
      ->delimiter(',')
      ->capture_default_str();
  b->add_option("--size", bench.size, "Square input side in pixels")->check(CLI::PositiveNumber)->capture_default_str();
  b->add_option("--batch", bench.batch, "Images per encode")->check(CLI::PositiveNumber)->capture_default_str();
  b->add_option("--repeat", bench.repeat, "Timed encodes per variant (median reported)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  b->add_option("--device", bench.device, "cpu, cuda or cuda:N")->capture_default_str();
  b->add_option("--json", bench.json_path, "Also write the results as JSON to this file");
  b->callback([&action] { action = [] { run_radio_bench(bench); }; });
}

}  // namespace fibertune::cli
