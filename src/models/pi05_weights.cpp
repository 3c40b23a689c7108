#include "models/pi05_weights.h"

#include <fmt/format.h>
#include <fstream>
#include <functional>
#include <nlohmann/json.hpp>
#include <set>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/shape_text.h"
#include "io/safetensors.h"
#include "nn/tensor_file.h"

namespace fibertune {
namespace {

using Json = nlohmann::json;

const std::string kEmbed = "paligemma_with_expert.paligemma.model.language_model.embed_tokens.weight";
const std::string kLmHead = "paligemma_with_expert.paligemma.lm_head.weight";
const std::string kExpertLmHead = "paligemma_with_expert.gemma_expert.lm_head.weight";
const std::string kExpertPrefix = "paligemma_with_expert.gemma_expert.model.";

// A tensor of the checkpoint, read only when copied.
struct Source {
  std::vector<int64_t> shape;
  std::string dtype;
  std::function<torch::Tensor()> read;
};

// LeRobot's renames and prefix, applied to one checkpoint name.
std::string canonical_name(std::string name) {
  if (name.starts_with("model.")) name = name.substr(6);
  if (name.starts_with("action_time_mlp_")) name = "time_mlp_" + name.substr(16);
  return name;
}

// Why a checkpoint name is not copied, or "" when it should be.
std::string ignore_reason(const std::string& name, bool has_embed) {
  if (name == kExpertLmHead) return "the action expert's lm_head is unused by pi0.5";
  if (name == kLmHead && has_embed) return "tied to embed_tokens, which the checkpoint also holds (that one is used)";
  if (name.starts_with("state_proj.")) return "pi0's state projection; pi0.5 has no state token";
  if (name.starts_with(kExpertPrefix) && name.ends_with("norm.weight"))
    return "the expert's norms are adaRMS (dense only, no weight)";
  return "";
}

std::string list_text(const std::vector<std::string>& items) {
  constexpr size_t kShown = 40;
  std::string out;
  for (size_t i = 0; i < items.size() && i < kShown; ++i) out += (i ? ", " : "") + items[i];
  if (items.size() > kShown) out += fmt::format(", ... and {} more", items.size() - kShown);
  return out;
}

WeightsReport load_from_sources(Pi05Impl& model, std::map<std::string, Source> raw, const std::string& label) {
  std::map<std::string, Source> sources;
  std::set<std::string> dtypes;
  for (auto& [name, src] : raw) {
    dtypes.insert(src.dtype);
    sources[canonical_name(name)] = std::move(src);
  }
  WeightsReport report;
  for (const auto& d : dtypes) report.source_dtype += (report.source_dtype.empty() ? "" : "+") + d;
  const bool has_embed = sources.count(kEmbed) > 0;
  if (!has_embed && sources.count(kLmHead) > 0) {
    sources[kEmbed] = sources[kLmHead];
    sources.erase(kLmHead);
  }
  for (auto it = sources.begin(); it != sources.end();) {
    const auto reason = ignore_reason(it->first, has_embed);
    if (reason.empty()) {
      ++it;
      continue;
    }
    report.ignored.push_back(it->first + " (" + reason + ")");
    it = sources.erase(it);
  }

  std::vector<std::string> missing, misshaped;
  std::vector<std::pair<torch::Tensor, std::function<torch::Tensor()>>> copies;
  for (auto& item : model.named_parameters(/*recurse=*/true)) {
    const auto it = sources.find(item.key());
    if (it == sources.end()) {
      missing.push_back(item.key() == kEmbed ? kEmbed + " (or its tied " + kLmHead + ")" : item.key());
      continue;
    }
    const auto expected = item.value().sizes().vec();
    if (it->second.shape != expected) {
      misshaped.push_back(item.key() + " expected " + shape_text(expected) + " got " + shape_text(it->second.shape));
    } else {
      copies.emplace_back(item.value(), it->second.read);
    }
    sources.erase(it);
  }
  std::vector<std::string> unexpected;
  for (const auto& [name, src] : sources) unexpected.push_back(name);
  if (!missing.empty() || !unexpected.empty() || !misshaped.empty()) {
    std::string msg = label + ": not a " + model.config.name + " checkpoint:";
    if (!missing.empty()) msg += fmt::format(" {} missing [{}];", missing.size(), list_text(missing));
    if (!unexpected.empty()) msg += fmt::format(" {} unexpected [{}];", unexpected.size(), list_text(unexpected));
    if (!misshaped.empty()) msg += fmt::format(" {} mis-shaped [{}];", misshaped.size(), list_text(misshaped));
    fail(msg);
  }
  torch::NoGradGuard no_grad;
  for (auto& [param, read] : copies) param.copy_(read());
  return report;
}

}  // namespace

WeightsReport load_pi05_weights(Pi05Impl& model, const std::filesystem::path& checkpoint) {
  auto ckpt = std::make_shared<safetensors::Checkpoint>(safetensors::Checkpoint::open(checkpoint));
  std::map<std::string, Source> sources;
  for (const auto& name : ckpt->names()) {
    const auto ref = ckpt->find(name);
    const auto& info = *ref.info;
    const auto dtype = info.dtype;
    check(dtype == safetensors::DType::kF32 || dtype == safetensors::DType::kBF16 ||
              dtype == safetensors::DType::kF16 || dtype == safetensors::DType::kF64,
          ckpt->path().string(), ": tensor '", name, "' has dtype ", safetensors::dtype_name(dtype),
          ", expected a float type");
    // The view keeps the mapping alive; copy_ converts to the parameter's dtype and device.
    sources[name] = {info.shape, std::string(safetensors::dtype_name(dtype)),
                     [ckpt, ref] { return to_tensor(*ref.file, *ref.info, /*copy=*/false); }};
  }
  return load_from_sources(model, std::move(sources), ckpt->path().string());
}

WeightsReport load_pi05_weights(Pi05Impl& model, const std::map<std::string, torch::Tensor>& tensors) {
  std::map<std::string, Source> sources;
  for (const auto& [name, t] : tensors) {
    sources[name] = {t.sizes().vec(), std::string(c10::toString(t.scalar_type())), [t] { return t; }};
  }
  return load_from_sources(model, std::move(sources), "pi0.5 tensors");
}

std::vector<std::pair<std::string, torch::Tensor>> pi05_checkpoint_tensors(Pi05Impl& model,
                                                                           const torch::Tensor& expert_lm_head) {
  std::vector<std::pair<std::string, torch::Tensor>> out;
  for (auto& item : model.named_parameters(/*recurse=*/true)) {
    out.emplace_back(item.key() == kEmbed ? kLmHead : item.key(), item.value().detach());
  }
  if (expert_lm_head.defined()) out.emplace_back(kExpertLmHead, expert_lm_head.detach());
  return out;
}

void save_pi05_lerobot(Pi05Impl& model, const std::filesystem::path& dir, std::optional<torch::ScalarType> dtype,
                       const torch::Tensor& expert_lm_head) {
  const auto storable = [](torch::ScalarType t) { return t == torch::kFloat || t == torch::kBFloat16; };
  if (dtype && !storable(*dtype)) fail(dir.string(), ": export dtype must be F32 or BF16, got ", c10::toString(*dtype));
  auto tensors = pi05_checkpoint_tensors(model, expert_lm_head);
  bool any_bf16 = false;
  for (auto& [name, t] : tensors) {
    const auto target = dtype.value_or(t.scalar_type());
    check(storable(target), dir.string(), ": tensor '", name, "' is ", c10::toString(target),
          ", expected F32 or BF16 (pass an export dtype to convert)");
    any_bf16 = any_bf16 || target == torch::kBFloat16;
    t = t.to(torch::kCPU, target).contiguous();
  }
  std::filesystem::create_directories(dir);
  save_tensors(dir / "model.safetensors", tensors, {{"format", "pt"}});
  const auto& c = model.config;
  Json j = {{"type", "pi05"},
            {"fibertune_config", c.name},
            {"chunk_size", c.chunk_size},
            {"n_action_steps", c.chunk_size},
            {"max_action_dim", c.max_action_dim},
            {"max_state_dim", c.max_state_dim},
            {"tokenizer_max_length", c.tokenizer_max_length},
            {"num_inference_steps", c.num_inference_steps},
            {"min_period", c.min_period},
            {"max_period", c.max_period},
            {"dtype", any_bf16 ? "bfloat16" : "float32"}};
  if (c.name == "pi05") {
    j["paligemma_variant"] = "gemma_2b";
    j["action_expert_variant"] = "gemma_300m";
  }
  write_file_atomically(dir / "config.json", j.dump(2) + "\n");
}

Pi05 load_pi05(const std::filesystem::path& dir, WeightsReport* report) {
  const auto config = pi05_config_from_json(dir / "config.json");
  Pi05 model(config);
  auto r = load_pi05_weights(*model, dir);
  if (report != nullptr) *report = std::move(r);
  return model;
}

}  // namespace fibertune
