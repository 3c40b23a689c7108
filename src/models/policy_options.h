// How a policy is built (TOML keys `policy.*`), saved in every checkpoint's processor file.
// Torch-free.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>

namespace fibertune {

// Construction settings (TOML keys `policy.*`; bound in train/train_config.cpp).
struct PolicyOptions {
  // policy.name: a named config of models/configs.h ("pi05", "pi05-tiny", "pi05-mini").
  std::string name = "pi05-tiny";
  // policy.pretrained: a LeRobot-format directory (config.json + model.safetensors, e.g.
  // lerobot/pi05_base) to start from (the trainer also takes a run or checkpoint here:
  // train/policy_source.h policy_weights_folder); empty: random initialisation from policy.init_seed (for
  // tests and the embedded benchmark's from-scratch runs).
  std::filesystem::path pretrained;
  uint64_t init_seed = 0;
  // policy.tokenizer: the SentencePiece model (pi0.5: PaliGemma's tokenizer.model); empty: the
  // tiny tokenizer shipped in assets/tokenizer/ (only valid for the tiny configs).
  std::filesystem::path tokenizer;
  // policy.dtype: "float32", or "bfloat16" (CUDA; LeRobot's float32 modules stay float32).
  std::string dtype = "float32";
  // policy.freeze_vision_encoder / policy.train_expert_only: LeRobot's freeze options.
  bool freeze_vision_encoder = false;
  bool train_expert_only = false;
  // policy.gradient_checkpointing: recompute each layer's activations in the backward pass.
  bool gradient_checkpointing = false;
  // policy.discrete_state: put the discretised state in the prompt (pi0.5; openpi's
  // pi05_libero sets it false).
  bool discrete_state = true;
};

}  // namespace fibertune
