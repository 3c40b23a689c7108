// pi0.5 tiny twin against the independent float64 reference (make_pi05_parity.py): every named
// intermediate of the training pass, the loss, the hooked tokens, gradients through the loss and
// through the hook, and 10-step Euler sampling, tensor by tensor.
#include <gtest/gtest.h>

#include <iostream>

#include "pi05_support.h"

namespace fibertune {
namespace {

using testing::pi05_reference;
using testing::relative_error;

constexpr double kTolF32 = 1e-5;
// The dump holds float32 roundings of float64 values, so float64 agrees to about 2^-24.
constexpr double kTolF64 = 3e-7;

struct Run {
  Pi05TrainOutput out;
  Pi05Trace trace;
};

Run run_reference_pass(Pi05& model, torch::ScalarType dtype) {
  const auto& ref = pi05_reference();
  const FiberTuneHook hook{true, ref["in.hook_layer"].item<int64_t>(), ref["in.hook_camera"].item<int64_t>()};
  Run r;
  auto obs = ref.observation();
  obs.images = obs.images.to(dtype);
  r.out = model->forward_train(obs, ref["in.actions"].to(dtype), ref["in.action_dim"].item<int64_t>(), hook,
                               {ref["in.noise"].to(dtype), ref["in.time"].to(dtype)}, &r.trace);
  return r;
}

// The reference gradient names (checkpoint names) mapped to our parameters.
torch::Tensor param(Pi05& model, const std::string& name) {
  const std::string lm_head = "paligemma_with_expert.paligemma.lm_head.weight";
  const auto key = name == lm_head ? "paligemma_with_expert.paligemma.model.language_model.embed_tokens.weight" : name;
  return model->named_parameters()[key];
}

void expect_matches(Pi05& model, const Run& r, double tol) {
  const auto& ref = pi05_reference();
  int compared = 0;
  double worst = 0;
  std::string worst_name;
  for (const auto& [name, expected] : ref.t) {
    if (!name.starts_with("out.") || name.starts_with("out.grad.") || name == "out.sample.actions") continue;
    const auto key = name.substr(4);
    torch::Tensor got;
    if (key == "hook") {
      got = r.out.hooked;
    } else if (key == "loss") {
      got = r.out.task_loss;
    } else {
      ASSERT_TRUE(r.trace.count(key)) << "no intermediate named " << key;
      got = r.trace.at(key);
    }
    if (got.scalar_type() == torch::kLong || got.scalar_type() == torch::kBool) {
      EXPECT_TRUE(torch::equal(got.to(torch::kLong), expected.to(torch::kLong))) << key;
    } else {
      const double err = relative_error(got, expected);
      EXPECT_LE(err, tol) << key;
      if (err > worst) worst = err, worst_name = key;
    }
    ++compared;
  }
  EXPECT_GE(compared, 15);
  std::cout << "  " << compared << " intermediates, worst relative error " << worst << " (" << worst_name << ")\n";

  // Gradients of the loss, then of <hook, R> (the graph FiberTune's terms use).
  const auto grad_of = [&](const torch::Tensor& root, const std::string& prefix) {
    std::vector<std::string> names;
    std::vector<torch::Tensor> params;
    for (const auto& [name, t] : ref.t) {
      if (!name.starts_with(prefix)) continue;
      names.push_back(name);
      params.push_back(param(model, name.substr(prefix.size())));
    }
    ASSERT_FALSE(params.empty());
    const auto grads = torch::autograd::grad({root}, params, {}, /*retain_graph=*/true);
    double worst_grad = 0;
    for (size_t i = 0; i < grads.size(); ++i) {
      const double err = relative_error(grads[i], ref[names[i]]);
      EXPECT_LE(err, tol) << names[i];
      worst_grad = std::max(worst_grad, err);
    }
    std::cout << "  " << grads.size() << " gradients (" << prefix << "*), worst relative error " << worst_grad << "\n";
  };
  grad_of(r.out.task_loss, "out.grad.loss.");
  grad_of((r.out.hooked * ref["in.r_hook"].to(r.out.hooked.scalar_type())).sum(), "out.grad.hook.");
}

TEST(Pi05Parity, TrainingPassMatchesReferenceFloat32) {
  auto model = testing::reference_pi05();
  const auto r = run_reference_pass(model, torch::kFloat);
  EXPECT_EQ(r.out.hooked.sizes(), torch::IntArrayRef({2, 16, 64}));
  expect_matches(model, r, kTolF32);
}

TEST(Pi05Parity, TrainingPassMatchesReferenceFloat64) {
  auto model = testing::reference_pi05();
  model->to(torch::kDouble);
  expect_matches(model, run_reference_pass(model, torch::kDouble), kTolF64);
}

TEST(Pi05Parity, ActivationRecomputeGivesTheSameGradients) {
  auto model = testing::reference_pi05();
  model->gradient_checkpointing = true;
  expect_matches(model, run_reference_pass(model, torch::kFloat), kTolF32);
}

TEST(Pi05Parity, SamplingWithPrefixCacheMatchesUncachedReference) {
  const auto& ref = pi05_reference();
  auto model = testing::reference_pi05();
  const auto actions = model->sample_actions(ref.observation(), ref["in.noise"]);
  EXPECT_LE(relative_error(actions, ref["out.sample.actions"]), kTolF32);
  model->to(torch::kDouble);
  auto obs = ref.observation();
  obs.images = obs.images.to(torch::kDouble);
  EXPECT_LE(relative_error(model->sample_actions(obs, ref["in.noise"].to(torch::kDouble)), ref["out.sample.actions"]),
            kTolF64);
}

}  // namespace
}  // namespace fibertune
