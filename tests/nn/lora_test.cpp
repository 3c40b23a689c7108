// LoRA adapters (nn/lora.h): the adapted layer against the merged one, merging, freezing, the
// tree-wide attach by target names, errors, and a small regression fitted by the adapters
// alone while the base weights stay bit-identical.
#include <ATen/CPUGeneratorImpl.h>
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <string>
#include <vector>

#include "nn/lora.h"
#include "support/test_support.h"

namespace fibertune::nn {
namespace {

using testing::error_of;

torch::nn::Linear make_linear(int64_t in, int64_t out, bool bias, uint64_t seed) {
  torch::manual_seed(seed);
  return torch::nn::Linear(torch::nn::LinearOptions(in, out).bias(bias));
}

double max_difference(const torch::Tensor& a, const torch::Tensor& b) {
  return (a.to(torch::kDouble) - b.to(torch::kDouble)).abs().max().item<double>();
}

TEST(Lora, StartsAsTheLayerAndMatchesTheMergedWeight) {
  auto layer = make_linear(24, 16, /*bias=*/true, 1);
  const auto x = torch::randn({3, 5, 24});
  const auto before = layer(x).detach();
  auto gen = at::make_generator<at::CPUGeneratorImpl>(7);
  auto adapter = attach_lora(layer, {.rank = 4, .alpha = 8}, "layer", &gen);
  EXPECT_EQ(adapter->scale, 2.0);
  EXPECT_TRUE(torch::equal(lora_linear(layer, x), before));  // B = 0: the identity update
  const double bound = 1 / std::sqrt(24.0);
  EXPECT_LE(adapter->A.abs().max().item<double>(), bound);
  EXPECT_GT(adapter->A.abs().max().item<double>(), 0.5 * bound);

  {
    torch::NoGradGuard no_grad;
    adapter->B.normal_(0, 0.5);
  }
  const auto merged_weight = layer->weight + 2.0 * torch::matmul(adapter->B, adapter->A);
  const auto expected = torch::nn::functional::linear(x, merged_weight, layer->bias);
  const auto adapted = lora_linear(layer, x).detach();
  EXPECT_LT(max_difference(adapted, expected), 1e-5);

  merge_lora(layer);
  EXPECT_EQ(lora_of(layer), nullptr);
  EXPECT_LT(max_difference(layer(x), adapted), 1e-5);
  EXPECT_TRUE(layer->weight.requires_grad());  // restored
  merge_lora(layer);                           // nothing attached: a no-op
}

TEST(Lora, TrainsOnlyTheAdapterAndPassesGradientsToTheInput) {
  auto layer = make_linear(8, 6, /*bias=*/true, 2);
  auto adapter = attach_lora(layer, {.rank = 2, .alpha = 2});
  EXPECT_FALSE(layer->weight.requires_grad());
  EXPECT_FALSE(layer->bias.requires_grad());
  std::vector<std::string> names;
  for (const auto& p : layer->named_parameters())
    if (p.value().requires_grad()) names.push_back(p.key());
  EXPECT_EQ(names, (std::vector<std::string>{"lora.A", "lora.B"}));

  const auto x = torch::randn({4, 8}, torch::requires_grad());
  lora_linear(layer, x).square().sum().backward();
  ASSERT_TRUE(x.grad().defined());  // through the frozen W: what reaches the hooked tokens
  EXPECT_GT(x.grad().abs().sum().item<double>(), 0);
  EXPECT_FALSE(layer->weight.grad().defined());
  EXPECT_TRUE(adapter->B.grad().defined());  // dL/dB = s * (x A^T)^T dL/dy, non-zero at B = 0
  EXPECT_GT(adapter->B.grad().abs().sum().item<double>(), 0);
}

TEST(Lora, KeepsTheInputDtypeOverABfloat16Base) {
  auto layer = make_linear(16, 16, /*bias=*/false, 3);
  layer->to(torch::kBFloat16);
  auto adapter = attach_lora(layer, {.rank = 4, .alpha = 4});
  EXPECT_EQ(adapter->A.scalar_type(), torch::kFloat);  // adapters train in float32
  const auto y = lora_linear(layer, torch::randn({2, 16}));
  EXPECT_EQ(y.scalar_type(), torch::kBFloat16);
}

struct TwoLayers : torch::nn::Module {
  TwoLayers() {
    torch::manual_seed(4);
    encoder = register_module("encoder", torch::nn::Linear(6, 32));
    decoder = register_module("decoder", torch::nn::Linear(32, 3));
    head = register_module("head", torch::nn::Linear(3, 3));
  }
  torch::Tensor forward(const torch::Tensor& x) { return lora_linear(decoder, torch::gelu(lora_linear(encoder, x))); }
  torch::nn::Linear encoder{nullptr}, decoder{nullptr}, head{nullptr};
};

TEST(Lora, AppliesToTheNamedLayersOfATree) {
  TwoLayers net;
  const auto adapted = apply_lora(net, {{"encoder", "decoder"}, ""}, {.rank = 2, .alpha = 4});
  EXPECT_EQ(adapted, (std::vector<std::string>{"encoder", "decoder"}));
  EXPECT_EQ(lora_of(net.head), nullptr);
  std::vector<std::string> trainable;
  for (const auto& p : net.named_parameters())
    if (p.value().requires_grad()) trainable.push_back(p.key());
  EXPECT_EQ(trainable, (std::vector<std::string>{"encoder.lora.A", "encoder.lora.B", "decoder.lora.A", "decoder.lora.B",
                                                 "head.weight", "head.bias"}));
  EXPECT_EQ(merge_all_lora(net), 2);
  EXPECT_EQ(merge_all_lora(net), 0);
  EXPECT_EQ(error_of([&] {
              apply_lora(net, {{"q_proj"}, ""}, {});
            }),
            "lora: no linear layer under '' is named one of the 1 targets");
  EXPECT_EQ(error_of([&] {
              apply_lora(net, {{"encoder"}, "enc"}, {});
            }),
            "lora: no linear layer under 'enc' is named one of the 1 targets");
}

TEST(Lora, RefusesBadOptionsAndASecondAdapter) {
  auto layer = make_linear(8, 4, /*bias=*/false, 5);
  EXPECT_EQ(error_of([&] { attach_lora(layer, {.rank = 5}, "q"); }),
            "lora: rank 5 must lie in [1, 4] for a 8 -> 4 layer");
  EXPECT_EQ(error_of([&] { attach_lora(layer, {.rank = 2, .alpha = 0}, "q"); }), "lora: alpha must be positive, got 0");
  EXPECT_EQ(error_of([&] { attach_lora(layer, {.rank = 2, .alpha = 1, .dropout = 1}, "q"); }),
            "lora: dropout must lie in [0, 1), got 1");
  EXPECT_TRUE(layer->weight.requires_grad());  // a refused attach changes nothing
  attach_lora(layer, {.rank = 2, .alpha = 2}, "q");
  EXPECT_EQ(error_of([&] { attach_lora(layer, {.rank = 2, .alpha = 2}, "q"); }), "lora: q already has an adapter");
}

// A target made by a rank-2 change of the network's own weights is fitted by rank-2 adapters
// alone; the frozen weights do not move by a bit.
TEST(Lora, FitsALowRankChangeWithTheAdaptersOnly) {
  TwoLayers teacher, student;
  {
    torch::NoGradGuard no_grad;
    torch::manual_seed(6);
    teacher.encoder->weight.add_(0.3 * torch::matmul(torch::randn({32, 2}), torch::randn({2, 6})));
    teacher.decoder->weight.add_(0.3 * torch::matmul(torch::randn({3, 2}), torch::randn({2, 32})));
  }
  const auto x = torch::randn({256, 6});
  const auto y = teacher.forward(x).detach();
  const auto encoder_weight = student.encoder->weight.clone();
  auto gen = at::make_generator<at::CPUGeneratorImpl>(8);
  apply_lora(student, {{"encoder", "decoder"}, ""}, {.rank = 2, .alpha = 2}, &gen);
  std::vector<torch::Tensor> params;
  for (const auto& p : student.parameters())
    if (p.requires_grad()) params.push_back(p);
  torch::optim::Adam adam(params, torch::optim::AdamOptions(1e-2));
  const auto loss = [&] { return torch::mse_loss(student.forward(x), y); };
  const double initial = loss().item<double>();
  for (int step = 0; step < 600; ++step) {
    adam.zero_grad();
    loss().backward();
    adam.step();
  }
  const double final_loss = loss().item<double>();
  EXPECT_LT(final_loss, initial / 100) << initial << " -> " << final_loss;
  EXPECT_TRUE(torch::equal(student.encoder->weight, encoder_weight));
}

}  // namespace
}  // namespace fibertune::nn
