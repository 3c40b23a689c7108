// LoRA: low-rank adapters on frozen linear layers (Hu et al. 2021, "LoRA: Low-Rank Adaptation
// of Large Language Models", Eq. 3). For a layer y = x W^T + b, W [out, in]:
//
//   y = x W^T + b + s * (dropout(x) A^T) B^T,    A [r, in], B [out, r], s = alpha / r
//
// A starts Kaiming-uniform (a = sqrt(5), i.e. U(-1/sqrt(in), 1/sqrt(in))) and B at zero, so an
// adapted layer starts as the layer itself; W and b are frozen, A and B train. Merging folds
// s B A into W (export), after which the layer is plain again.
// ref: microsoft/LoRA loralib/layers.py Linear (reset_parameters, forward, scaling);
// huggingface/peft src/peft/tuners/lora/layer.py (Linear.forward, get_delta_weight, merge).
//
// The adapter lives as the child "lora" of the torch::nn::Linear it adapts, so its tensors are
// named "<layer>.lora.A" and "<layer>.lora.B" in named_parameters() and in checkpoints, and
// gradients reach the layer's input through the frozen W as before.
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <string>
#include <vector>

namespace fibertune::nn {

struct LoraOptions {
  int64_t rank = 16;
  double alpha = 16;   // s = alpha / rank
  double dropout = 0;  // on the adapter's input only, in training mode
};

class LoraAdapterImpl : public torch::nn::Module {
 public:
  // Throws fibertune::Error on a rank outside [1, min(in, out)], alpha <= 0 or dropout outside [0, 1).
  LoraAdapterImpl(int64_t in_features, int64_t out_features, const LoraOptions& options,
                  at::Generator* generator = nullptr);

  // s (dropout(x) A^T) B^T: [..., in] -> [..., out], in x's dtype.
  torch::Tensor delta(const torch::Tensor& x);
  // s B A: [out, in], float32.
  torch::Tensor delta_weight() const;

  LoraOptions options;
  double scale;
  torch::Tensor A;                   // [r, in]
  torch::Tensor B;                   // [out, r]
  bool weight_was_trainable = true;  // restored by merge_lora
  bool bias_was_trainable = true;
};
TORCH_MODULE(LoraAdapter);

// Attaches an adapter to `layer` and freezes its weight and bias. Throws fibertune::Error
// naming `name` when the layer already has one.
LoraAdapter attach_lora(torch::nn::Linear& layer, const LoraOptions& options, const std::string& name = "linear",
                        at::Generator* generator = nullptr);
// The adapter attached to `layer`, or nullptr.
LoraAdapterImpl* lora_of(const torch::nn::Linear& layer);
// layer(x) plus the adapter's delta when one is attached; x is first cast to the weight dtype.
torch::Tensor lora_linear(torch::nn::Linear& layer, const torch::Tensor& x);
// Folds the adapter into W (W += s B A, in W's dtype), removes it and restores the layer's
// trainability. A layer without an adapter is left alone.
void merge_lora(torch::nn::Linear& layer);

// Which linear layers of a module tree get adapters: those whose own name (the last part of
// the dotted path) is one of `names`, below the dotted prefix `under` ("" for anywhere).
struct LoraTargets {
  std::vector<std::string> names;
  std::string under;
};

// Attaches adapters to every matching torch::nn::Linear under `root`; returns their dotted
// paths in named_modules() order. Throws fibertune::Error when nothing matches.
std::vector<std::string> apply_lora(torch::nn::Module& root, const LoraTargets& targets, const LoraOptions& options,
                                    at::Generator* generator = nullptr);
// merge_lora on every adapted linear layer below `root`; returns how many were merged.
int64_t merge_all_lora(torch::nn::Module& root);

}  // namespace fibertune::nn
