// The two feed-forward blocks of the pi0.5 towers, with GELU in its tanh approximation.
//   GatedMlp (Gemma, the action expert):  down(gelu_tanh(gate(x)) * up(x)), no biases
//                                         ref: HF modeling_gemma.py GemmaMLP; openpi gemma.py FeedForward
//   VitMlp (SigLIP):                       fc2(gelu_tanh(fc1(x))), with biases
//                                         ref: HF modeling_siglip.py SiglipMLP
// Inputs are cast to the weights' dtype, so a block may sit in a tower of another precision.
#pragma once

#include <torch/torch.h>

#include <cstdint>

namespace fibertune::nn {

// gelu(x) with the tanh approximation (PyTorch approximate="tanh").
torch::Tensor gelu_tanh(const torch::Tensor& x);

// linear(x) with x first cast to the layer's weight dtype.
torch::Tensor linear_as(torch::nn::Linear& layer, const torch::Tensor& x);

struct GatedMlpOptions {
  GatedMlpOptions(int64_t width, int64_t hidden) : width_(width), hidden_(hidden) {}
  TORCH_ARG(int64_t, width);
  TORCH_ARG(int64_t, hidden);
};

class GatedMlpImpl : public torch::nn::Module {
 public:
  explicit GatedMlpImpl(const GatedMlpOptions& options);
  // [..., width] -> [..., width]
  torch::Tensor forward(const torch::Tensor& x);

  GatedMlpOptions options;
  torch::nn::Linear gate_proj{nullptr}, up_proj{nullptr}, down_proj{nullptr};
};
TORCH_MODULE(GatedMlp);

struct VitMlpOptions {
  VitMlpOptions(int64_t width, int64_t hidden) : width_(width), hidden_(hidden) {}
  TORCH_ARG(int64_t, width);
  TORCH_ARG(int64_t, hidden);
};

class VitMlpImpl : public torch::nn::Module {
 public:
  explicit VitMlpImpl(const VitMlpOptions& options);
  // [..., width] -> [..., width]
  torch::Tensor forward(const torch::Tensor& x);

  VitMlpOptions options;
  torch::nn::Linear fc1{nullptr}, fc2{nullptr};
};
TORCH_MODULE(VitMlp);

}  // namespace fibertune::nn
