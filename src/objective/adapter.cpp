#include "objective/adapter.h"

#include <cmath>

#include "core/error.h"

namespace fibertune {
namespace {

// PyTorch's default nn.Linear init: weight ~ kaiming_uniform(a = sqrt(5)), which is
// U(-1/sqrt(fan_in), 1/sqrt(fan_in)), and bias ~ U(-1/sqrt(fan_in), 1/sqrt(fan_in)).
void init_linear(torch::nn::Linear& linear, at::Generator& gen) {
  const double bound = 1.0 / std::sqrt(static_cast<double>(linear->weight.size(1)));
  auto w = torch::empty(linear->weight.sizes(), torch::kFloat).uniform_(-bound, bound, gen);
  auto b = torch::empty(linear->bias.sizes(), torch::kFloat).uniform_(-bound, bound, gen);
  linear->weight.copy_(w);
  linear->bias.copy_(b);
}

}  // namespace

FixedAdapterImpl::FixedAdapterImpl(const FixedAdapterOptions& opts) : options(opts) {
  check(options.in_features() > 0 && options.out_features() > 0 && options.hidden() > 0,
        "adapter: widths must be positive (d = ", options.in_features(), ", d_t = ", options.out_features(),
        ", hidden = ", options.hidden(), ")");
  ln = register_module(
      "ln", torch::nn::LayerNorm(torch::nn::LayerNormOptions({options.in_features()}).eps(options.layer_norm_eps())));
  fc1 = register_module("fc1", torch::nn::Linear(options.in_features(), options.hidden()));
  fc2 = register_module("fc2", torch::nn::Linear(options.hidden(), options.hidden()));
  fc3 = register_module("fc3", torch::nn::Linear(options.hidden(), options.out_features()));
  reset_from_seed();
}

void FixedAdapterImpl::reset_from_seed() {
  torch::NoGradGuard no_grad;
  auto gen = at::detail::createCPUGenerator(options.seed());
  init_linear(fc1, gen);
  init_linear(fc2, gen);
  init_linear(fc3, gen);
  ln->weight.fill_(1.0);
  ln->bias.zero_();
  // Frozen: autograd then tracks only the token path, never weight gradients.
  for (auto& p : parameters()) p.set_requires_grad(false);
}

torch::Tensor FixedAdapterImpl::forward(const torch::Tensor& tokens) {
  auto h = torch::silu(fc1(ln(tokens)));
  h = torch::silu(fc2(h));
  return fc3(h);
}

}  // namespace fibertune
