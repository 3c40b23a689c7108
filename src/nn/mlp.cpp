#include "nn/mlp.h"

namespace fibertune::nn {

torch::Tensor gelu_tanh(const torch::Tensor& x) { return torch::gelu(x, "tanh"); }

torch::Tensor linear_as(torch::nn::Linear& layer, const torch::Tensor& x) {
  return layer(x.to(layer->weight.scalar_type()));
}

GatedMlpImpl::GatedMlpImpl(const GatedMlpOptions& options_) : options(options_) {
  const auto no_bias = [](int64_t in, int64_t out) { return torch::nn::LinearOptions(in, out).bias(false); };
  gate_proj = register_module("gate_proj", torch::nn::Linear(no_bias(options.width(), options.hidden())));
  up_proj = register_module("up_proj", torch::nn::Linear(no_bias(options.width(), options.hidden())));
  down_proj = register_module("down_proj", torch::nn::Linear(no_bias(options.hidden(), options.width())));
}

torch::Tensor GatedMlpImpl::forward(const torch::Tensor& x) {
  const auto h = x.to(gate_proj->weight.scalar_type());
  return down_proj(gelu_tanh(gate_proj(h)) * up_proj(h));
}

VitMlpImpl::VitMlpImpl(const VitMlpOptions& options_) : options(options_) {
  fc1 = register_module("fc1", torch::nn::Linear(options.width(), options.hidden()));
  fc2 = register_module("fc2", torch::nn::Linear(options.hidden(), options.width()));
}

torch::Tensor VitMlpImpl::forward(const torch::Tensor& x) { return fc2(gelu_tanh(linear_as(fc1, x))); }

}  // namespace fibertune::nn
