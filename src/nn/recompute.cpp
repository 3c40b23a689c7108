#include "nn/recompute.h"

#include <torch/csrc/autograd/custom_function.h>

namespace fibertune::nn {
namespace {

using torch::autograd::AutogradContext;
using torch::autograd::variable_list;

// What backward needs besides the saved inputs; held by the autograd node through a capsule.
struct RecomputeBody : torch::CustomClassHolder {
  BlockFn fn;
  size_t num_inputs = 0;
  std::vector<torch::Tensor> params;
};

struct RecomputeFunction : torch::autograd::Function<RecomputeFunction> {
  // `all` = inputs followed by params, so the engine wires gradient edges to both.
  // (An at::TensorList, not a vector: the autograd wrapper only sees tensors inside TensorLists.)
  static variable_list forward(AutogradContext* ctx, c10::intrusive_ptr<RecomputeBody> body, at::TensorList all) {
    std::vector<torch::Tensor> inputs(all.begin(), all.begin() + static_cast<std::ptrdiff_t>(body->num_inputs));
    ctx->save_for_backward(inputs);
    ctx->saved_data["body"] = c10::IValue::make_capsule(body);
    return body->fn(inputs);
  }

  static variable_list backward(AutogradContext* ctx, variable_list grad_outputs) {
    auto body = c10::static_intrusive_pointer_cast<RecomputeBody>(ctx->saved_data["body"].toCapsule());
    const auto saved = ctx->get_saved_variables();
    std::vector<torch::Tensor> inputs;
    inputs.reserve(saved.size());
    for (const auto& s : saved) inputs.push_back(s.detach().requires_grad_(s.requires_grad()));

    std::vector<torch::Tensor> outputs;
    {
      torch::AutoGradMode grad_on(true);
      outputs = body->fn(inputs);
    }
    std::vector<torch::Tensor> roots, root_grads;
    for (size_t j = 0; j < outputs.size() && j < grad_outputs.size(); ++j) {
      if (outputs[j].defined() && outputs[j].requires_grad() && grad_outputs[j].defined()) {
        roots.push_back(outputs[j]);
        root_grads.push_back(grad_outputs[j]);
      }
    }
    // One slot for `body`, then one per element of `all`.
    variable_list result(1 + inputs.size() + body->params.size());
    std::vector<torch::Tensor> wrt;
    std::vector<size_t> slot;
    for (size_t i = 0; i < inputs.size(); ++i) {
      if (inputs[i].requires_grad()) {
        wrt.push_back(inputs[i]);
        slot.push_back(1 + i);
      }
    }
    for (size_t k = 0; k < body->params.size(); ++k) {
      if (body->params[k].requires_grad()) {
        wrt.push_back(body->params[k]);
        slot.push_back(1 + inputs.size() + k);
      }
    }
    if (roots.empty() || wrt.empty()) return result;
    const auto grads = torch::autograd::grad(roots, wrt, root_grads, /*retain_graph=*/false,
                                             /*create_graph=*/false, /*allow_unused=*/true);
    for (size_t i = 0; i < grads.size(); ++i) result[slot[i]] = grads[i];
    return result;
  }
};

}  // namespace

std::vector<torch::Tensor> recompute(const BlockFn& fn, const std::vector<torch::Tensor>& inputs,
                                     const std::vector<torch::Tensor>& params) {
  bool any_grad = false;
  for (const auto& t : inputs) any_grad = any_grad || (t.defined() && t.requires_grad());
  for (const auto& t : params) any_grad = any_grad || (t.defined() && t.requires_grad());
  if (!torch::GradMode::is_enabled() || !any_grad) return fn(inputs);

  auto body = c10::make_intrusive<RecomputeBody>();
  body->fn = fn;
  body->num_inputs = inputs.size();
  body->params = params;
  variable_list all(inputs.begin(), inputs.end());
  all.insert(all.end(), params.begin(), params.end());
  return RecomputeFunction::apply(body, at::TensorList(all));
}

}  // namespace fibertune::nn
