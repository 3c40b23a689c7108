// Checkpoint name tables: pi0.5 in the lerobot/pi05_base layout.
//
// The layout is openpi's PyTorch module names without LeRobot's `model.` prefix (a checkpoint
// saved by LeRobot after fine-tuning carries the prefix; both are accepted). Our module names
// are the checkpoint's, so the table is the identity except for:
//   - paligemma_with_expert.paligemma.lm_head.weight: the tied token embedding; pi05_base stores
//     only this one, so it fills language_model.embed_tokens.weight. A checkpoint that also holds
//     embed_tokens.weight (LeRobot after fine-tuning: the trained copy) uses that one and the
//     lm_head is ignored.
//   - paligemma_with_expert.gemma_expert.lm_head.weight: unused by pi0.5, ignored.
//   - LeRobot's renames: action_time_mlp_{in,out} -> time_mlp_{in,out}; state_proj.* (pi0 only)
//     and plain `.weight` keys of the expert's adaRMS norms are ignored.
// ref: pi05_lerobot.md section 2; LeRobot PI05Policy._fix_pytorch_state_dict_keys
#pragma once

#include <torch/torch.h>

#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "models/configs.h"
#include "models/pi05.h"

namespace fibertune {

// What a load did besides copying the tensors it expects: names it ignored (each with why).
struct WeightsReport {
  std::vector<std::string> ignored;
  std::string source_dtype;  // the checkpoint's float dtype(s), e.g. "BF16" or "F32"
};

// Copies the checkpoint tensors (F32, BF16, F16 or F64; converted to each parameter's dtype and
// device) into `model`. Every name the model expects must be present with its exact shape and
// no unknown name may remain; otherwise one fibertune::Error lists every missing, unexpected
// and mis-shaped name (shapes expected vs got).
WeightsReport load_pi05_weights(Pi05Impl& model, const std::filesystem::path& checkpoint);
// The same from tensors in memory (name -> tensor).
WeightsReport load_pi05_weights(Pi05Impl& model, const std::map<std::string, torch::Tensor>& tensors);

// The checkpoint names and tensors of `model` in the pi05_base layout (the embedding as
// paligemma.lm_head.weight), in module order. `expert_lm_head`, when defined, is written as the
// expert's unused lm_head (pi05_base has one; see pi05_weights.cpp).
std::vector<std::pair<std::string, torch::Tensor>> pi05_checkpoint_tensors(Pi05Impl& model,
                                                                           const torch::Tensor& expert_lm_head = {});

// Writes `dir`/model.safetensors (pi05_checkpoint_tensors) and `dir`/config.json (type pi05,
// the variant names and the fields above), each file atomically. `dtype` kFloat or kBFloat16
// converts every tensor; std::nullopt keeps each tensor's own dtype, so a mixed-precision model
// (Pi05Impl::set_precision(kBFloat16): bf16 with LeRobot's float32 modules) saves and, through
// load_pi05 + set_precision, reloads bit-exactly. config.json's "dtype" is then "bfloat16" when
// any tensor is bf16. Throws fibertune::Error naming `dir` for another dtype (requested or held).
void save_pi05_lerobot(Pi05Impl& model, const std::filesystem::path& dir, std::optional<torch::ScalarType> dtype,
                       const torch::Tensor& expert_lm_head = {});

// Loads `dir` (config.json + model.safetensors or its sharded index) into a new float32 model.
Pi05 load_pi05(const std::filesystem::path& dir, WeightsReport* report = nullptr);

}  // namespace fibertune
