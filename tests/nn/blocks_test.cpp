// The pi0.5 building blocks against their formulas, in float64: Gemma RMSNorm and adaRMSNorm,
// RoPE, the GELU-tanh MLPs, and activation recompute (gradients equal to the plain pass).
#include <gtest/gtest.h>

#include <cmath>

#include "core/error.h"
#include "nn/mlp.h"
#include "nn/recompute.h"
#include "nn/rms_norm.h"
#include "nn/rope.h"

namespace fibertune::nn {
namespace {

const auto kF64 = torch::TensorOptions().dtype(torch::kDouble);

double max_diff(const torch::Tensor& a, const torch::Tensor& b) { return (a - b).abs().max().item<double>(); }

TEST(RmsNorm, PlainMatchesOnePlusWeightFormula) {
  torch::manual_seed(1);
  GemmaRmsNorm norm(GemmaRmsNormOptions(6));
  norm->to(torch::kDouble);
  {
    torch::NoGradGuard g;
    norm->weight.copy_(torch::randn({6}, kF64));
  }
  const auto x = torch::randn({2, 3, 6}, kF64);
  const auto expected = x / torch::sqrt(x.pow(2).mean(-1, true) + 1e-6) * (1 + norm->weight);
  const auto out = norm(x);
  EXPECT_LT(max_diff(out.y, expected), 1e-12);
  EXPECT_FALSE(out.gate.defined());
}

TEST(RmsNorm, ZeroWeightIsUnitRms) {
  GemmaRmsNorm norm(GemmaRmsNormOptions(8));
  const auto y = norm(torch::randn({4, 8}) * 7.0).y;
  EXPECT_LT((y.pow(2).mean(-1) - 1).abs().max().item<double>(), 1e-4);
}

TEST(RmsNorm, BFloat16InputKeepsDtypeAndFloat32Accuracy) {
  GemmaRmsNorm norm(GemmaRmsNormOptions(16));
  const auto x = (torch::randn({3, 16}) * 100).to(torch::kBFloat16);
  const auto y = norm(x).y;
  EXPECT_EQ(y.scalar_type(), torch::kBFloat16);
  const auto ref = rms_normalize(x.to(torch::kFloat), 1e-6);
  EXPECT_LT(max_diff(y.to(torch::kFloat), ref), 1e-2);  // one bf16 rounding of an O(1) value
}

TEST(AdaRmsNorm, SplitsScaleShiftGateInThatOrder) {
  torch::manual_seed(2);
  GemmaRmsNorm norm(GemmaRmsNormOptions(4).cond_dim(5));
  norm->to(torch::kDouble);
  EXPECT_FALSE(norm->weight.defined());
  const auto params = norm->named_parameters();
  EXPECT_TRUE(params.contains("dense.weight") && params.contains("dense.bias") && params.size() == 2);
  // Zero-initialised: identity modulation, zero gate.
  const auto x = torch::randn({2, 3, 4}, kF64);
  const auto cond = torch::randn({2, 5}, kF64);
  auto fresh = norm(x, cond);
  EXPECT_LT(max_diff(fresh.y, rms_normalize(x, 1e-6)), 1e-12);
  EXPECT_EQ(fresh.gate.abs().max().item<double>(), 0.0);
  {
    torch::NoGradGuard g;
    norm->dense->weight.copy_(torch::randn({12, 5}, kF64));
    norm->dense->bias.copy_(torch::randn({12}, kF64));
  }
  const auto mod = torch::addmm(norm->dense->bias, cond, norm->dense->weight.t());  // [2, 12]
  const auto scale = mod.narrow(1, 0, 4).unsqueeze(1), shift = mod.narrow(1, 4, 4).unsqueeze(1);
  const auto gate = mod.narrow(1, 8, 4).unsqueeze(1);
  const auto out = norm(x, cond);
  EXPECT_LT(max_diff(out.y, rms_normalize(x, 1e-6) * (1 + scale) + shift), 1e-12);
  EXPECT_LT(max_diff(out.gate, gate), 1e-12);
  EXPECT_LT(max_diff(gated_residual(x, out.y, out.gate), x + out.y * gate), 1e-12);
}

TEST(AdaRmsNorm, MissingConditioningIsAnError) {
  GemmaRmsNorm norm(GemmaRmsNormOptions(4).cond_dim(5));
  try {
    norm(torch::randn({1, 2, 4}));
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("conditioning must be [B, 5]"), std::string::npos) << e.what();
  }
  EXPECT_THROW(norm(torch::randn({1, 2, 4}), torch::randn({1, 4})), Error);
}

TEST(Rope, PositionZeroIsIdentityAndNormsArePreserved) {
  const auto x = torch::randn({2, 3, 5, 8}, kF64);
  const auto zero = rope_tables(torch::zeros({2, 5}, torch::kLong), 8, 10000.0, torch::kDouble);
  EXPECT_LT(max_diff(apply_rope(x, zero), x), 1e-15);
  const auto pos = torch::randint(0, 1000, {2, 5}, torch::kLong);
  const auto r = apply_rope(x, rope_tables(pos, 8, 10000.0, torch::kDouble));
  // Each (i, i + D/2) pair is rotated, so pair norms are unchanged.
  const auto pair_norm = [](const torch::Tensor& t) { return t.narrow(3, 0, 4).pow(2) + t.narrow(3, 4, 4).pow(2); };
  EXPECT_LT(max_diff(pair_norm(r), pair_norm(x)), 1e-10);
}

TEST(Rope, HalfSplitRotationFormula) {
  // Pair i of a head rotates by angle p * 10000^(-2i/D): check one element by hand.
  const auto x = torch::randn({1, 1, 1, 4}, kF64);
  const double p = 7.0;
  const auto r = apply_rope(x, rope_tables(torch::full({1, 1}, p, kF64), 4, 10000.0, torch::kDouble));
  const double a1 = p * std::pow(10000.0, -2.0 / 4.0);
  const double x1 = x[0][0][0][1].item<double>(), x3 = x[0][0][0][3].item<double>();
  EXPECT_NEAR(r[0][0][0][1].item<double>(), x1 * std::cos(a1) - x3 * std::sin(a1), 1e-12);
  EXPECT_NEAR(r[0][0][0][3].item<double>(), x3 * std::cos(a1) + x1 * std::sin(a1), 1e-12);
}

TEST(Rope, ScoresDependOnlyOnRelativePosition) {
  const auto q = torch::randn({1, 1, 1, 16}, kF64), k = torch::randn({1, 1, 1, 16}, kF64);
  const auto score = [&](double m, double n) {
    const auto rq = apply_rope(q, rope_tables(torch::full({1, 1}, m, kF64), 16, 10000.0, torch::kDouble));
    const auto rk = apply_rope(k, rope_tables(torch::full({1, 1}, n, kF64), 16, 10000.0, torch::kDouble));
    return (rq * rk).sum().item<double>();
  };
  EXPECT_NEAR(score(3, 10), score(103, 110), 1e-9);
  EXPECT_NEAR(score(0, 5), score(50, 55), 1e-9);
}

TEST(Mlp, GeluTanhFormula) {
  const auto x = torch::linspace(-6, 6, 101, kF64);
  const auto expected = 0.5 * x * (1 + torch::tanh(std::sqrt(2.0 / M_PI) * (x + 0.044715 * x.pow(3))));
  EXPECT_LT(max_diff(gelu_tanh(x), expected), 1e-12);
}

TEST(Mlp, GatedAndVitMatchTheirFormulas) {
  torch::manual_seed(3);
  GatedMlp gated(GatedMlpOptions(6, 10));
  gated->to(torch::kDouble);
  const auto names = gated->named_parameters();
  EXPECT_EQ(names.size(), 3U);  // gate_proj, up_proj, down_proj without biases
  const auto x = torch::randn({2, 6}, kF64);
  const auto expected =
      torch::mm(gelu_tanh(torch::mm(x, gated->gate_proj->weight.t())) * torch::mm(x, gated->up_proj->weight.t()),
                gated->down_proj->weight.t());
  EXPECT_LT(max_diff(gated(x), expected), 1e-12);

  VitMlp vit(VitMlpOptions(6, 10));
  vit->to(torch::kDouble);
  const auto h = gelu_tanh(torch::addmm(vit->fc1->bias, x, vit->fc1->weight.t()));
  EXPECT_LT(max_diff(vit(x), torch::addmm(vit->fc2->bias, h, vit->fc2->weight.t())), 1e-12);
}

TEST(Recompute, GradientsEqualThePlainPass) {
  torch::manual_seed(4);
  GatedMlp mlp(GatedMlpOptions(5, 7));
  GemmaRmsNorm norm(GemmaRmsNormOptions(5).cond_dim(3));
  mlp->to(torch::kDouble);
  norm->to(torch::kDouble);
  {
    torch::NoGradGuard g;
    norm->dense->weight.normal_();
    norm->dense->bias.normal_();
  }
  const BlockFn block = [&](const std::vector<torch::Tensor>& in) {
    const auto n = norm(in[0], in[1]);
    const auto h = gated_residual(in[0], mlp(n.y), n.gate);
    return std::vector{h, h.pow(2).sum(-1)};  // two outputs, both used
  };
  std::vector<torch::Tensor> params = mlp->parameters();
  for (auto& p : norm->parameters()) params.push_back(p);
  const auto run = [&](bool checkpointed) {
    const auto x = torch::randn({2, 4, 5}, torch::TensorOptions().dtype(torch::kDouble)).requires_grad_(true);
    const auto c = torch::randn({2, 3}, kF64).requires_grad_(true);
    const auto out = checkpointed ? recompute(block, {x, c}, params) : block({x, c});
    (out[0].sin().sum() + out[1].sum()).backward();
    std::vector<torch::Tensor> grads{x.grad().clone(), c.grad().clone()};
    for (auto& p : params) {
      grads.push_back(p.grad().clone());
      p.mutable_grad().reset();
    }
    return std::make_pair(out[0].detach(), grads);
  };
  torch::manual_seed(9);
  const auto plain = run(false);
  torch::manual_seed(9);
  const auto ckpt = run(true);
  EXPECT_LT(max_diff(plain.first, ckpt.first), 1e-15);
  ASSERT_EQ(plain.second.size(), ckpt.second.size());
  for (size_t i = 0; i < plain.second.size(); ++i) {
    EXPECT_LT(max_diff(plain.second[i], ckpt.second[i]), 1e-12) << "gradient " << i;
  }
}

TEST(Recompute, KeepsNoActivationsAndSkipsFrozenParameters) {
  GatedMlp mlp(GatedMlpOptions(4, 6));
  for (auto& p : mlp->parameters()) p.requires_grad_(false);
  mlp->gate_proj->weight.requires_grad_(true);
  int calls = 0;
  const BlockFn block = [&](const std::vector<torch::Tensor>& in) {
    ++calls;
    return std::vector{mlp(in[0])};
  };
  const auto x = torch::randn({3, 4});  // the input needs no gradient
  const auto out = recompute(block, {x}, mlp->parameters());
  EXPECT_EQ(calls, 1);
  EXPECT_TRUE(out[0].requires_grad());
  out[0].sum().backward();
  EXPECT_EQ(calls, 2);  // recomputed once in backward
  EXPECT_TRUE(mlp->gate_proj->weight.grad().defined());
  EXPECT_FALSE(mlp->up_proj->weight.grad().defined());
  // With grad mode off it is a plain call.
  torch::NoGradGuard g;
  recompute(block, {x}, mlp->parameters());
  EXPECT_EQ(calls, 3);
}

}  // namespace
}  // namespace fibertune::nn
