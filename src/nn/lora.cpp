#include "nn/lora.h"

#include <algorithm>
#include <cmath>

#include "core/error.h"

namespace fibertune::nn {
namespace {

constexpr const char* kChild = "lora";

}  // namespace

LoraAdapterImpl::LoraAdapterImpl(int64_t in_features, int64_t out_features, const LoraOptions& options_,
                                 at::Generator* generator)
    : options(options_), scale(options_.alpha / static_cast<double>(options_.rank)) {
  check(options.rank >= 1 && options.rank <= std::min(in_features, out_features), "lora: rank ", options.rank,
        " must lie in [1, ", std::min(in_features, out_features), "] for a ", in_features, " -> ", out_features,
        " layer");
  check(options.alpha > 0, "lora: alpha must be positive, got ", options.alpha);
  check(options.dropout >= 0 && options.dropout < 1, "lora: dropout must lie in [0, 1), got ", options.dropout);
  // kaiming_uniform_(a = sqrt(5)): gain sqrt(2 / (1 + 5)), bound gain * sqrt(3 / fan_in) = 1 / sqrt(fan_in).
  // `generator` (optional) makes the draw reproducible apart from the global seed.
  const double bound = 1.0 / std::sqrt(static_cast<double>(in_features));
  const auto draw = generator ? c10::optional<at::Generator>(*generator) : c10::nullopt;
  torch::NoGradGuard no_grad;
  A = register_parameter("A", torch::empty({options.rank, in_features}).uniform_(-bound, bound, draw));
  B = register_parameter("B", torch::zeros({out_features, options.rank}));
}

torch::Tensor LoraAdapterImpl::delta(const torch::Tensor& x) {
  auto h = x.to(A.scalar_type());
  if (options.dropout > 0) h = torch::dropout(h, options.dropout, is_training());
  return (torch::matmul(torch::matmul(h, A.t()), B.t()) * scale).to(x.scalar_type());
}

torch::Tensor LoraAdapterImpl::delta_weight() const { return (torch::matmul(B, A) * scale).to(torch::kFloat); }

LoraAdapter attach_lora(torch::nn::Linear& layer, const LoraOptions& options, const std::string& name,
                        at::Generator* generator) {
  check(lora_of(layer) == nullptr, "lora: ", name, " already has an adapter");
  const auto& w = layer->weight;  // [out, in]
  LoraAdapter adapter(w.size(1), w.size(0), options, generator);
  adapter->to(w.device());
  adapter->weight_was_trainable = w.requires_grad();
  adapter->bias_was_trainable = layer->bias.defined() && layer->bias.requires_grad();
  layer->weight.set_requires_grad(false);
  if (layer->bias.defined()) layer->bias.set_requires_grad(false);
  layer->register_module(kChild, adapter);
  return adapter;
}

LoraAdapterImpl* lora_of(const torch::nn::Linear& layer) {
  const auto children = layer->named_children();
  const auto* child = children.find(kChild);
  return child == nullptr ? nullptr : dynamic_cast<LoraAdapterImpl*>(child->get());
}

torch::Tensor lora_linear(torch::nn::Linear& layer, const torch::Tensor& x) {
  const auto h = x.to(layer->weight.scalar_type());
  auto y = layer(h);
  if (auto* adapter = lora_of(layer)) y = y + adapter->delta(h);
  return y;
}

void merge_lora(torch::nn::Linear& layer) {
  auto* adapter = lora_of(layer);
  if (adapter == nullptr) return;
  {
    torch::NoGradGuard no_grad;
    auto& w = layer->weight;
    w.copy_((w.to(torch::kFloat) + adapter->delta_weight()).to(w.scalar_type()));
  }
  layer->weight.set_requires_grad(adapter->weight_was_trainable);
  if (layer->bias.defined()) layer->bias.set_requires_grad(adapter->bias_was_trainable);
  layer->unregister_module(kChild);
}

std::vector<std::string> apply_lora(torch::nn::Module& root, const LoraTargets& targets, const LoraOptions& options,
                                    at::Generator* generator) {
  std::vector<std::string> adapted;
  for (const auto& item : root.named_modules(/*name_prefix=*/"", /*include_self=*/false)) {
    const std::string& path = item.key();
    auto linear = std::dynamic_pointer_cast<torch::nn::LinearImpl>(item.value());
    const bool below = targets.under.empty() || path.starts_with(targets.under + ".");
    if (!linear || !below) continue;
    const auto dot = path.rfind('.');
    const std::string own = dot == std::string::npos ? path : path.substr(dot + 1);
    if (std::find(targets.names.begin(), targets.names.end(), own) == targets.names.end()) continue;
    torch::nn::Linear holder(linear);
    attach_lora(holder, options, path, generator);
    adapted.push_back(path);
  }
  check(!adapted.empty(), "lora: no linear layer under '", targets.under, "' is named one of the ",
        targets.names.size(), " targets");
  return adapted;
}

int64_t merge_all_lora(torch::nn::Module& root) {
  int64_t merged = 0;
  for (const auto& module : root.modules(/*include_self=*/false)) {
    auto linear = std::dynamic_pointer_cast<torch::nn::LinearImpl>(module);
    if (!linear) continue;
    torch::nn::Linear holder(linear);
    if (lora_of(holder) == nullptr) continue;
    merge_lora(holder);
    ++merged;
  }
  return merged;
}

}  // namespace fibertune::nn
