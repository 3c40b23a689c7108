// The full C-RADIOv3-L shape (slow: 320M parameters): a randomly initialised checkpoint written
// under the HF names, built here from the documented pattern (not from the module), loads with
// nothing missing or unexpected and encodes one 224 x 224 image.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <string>
#include <utility>
#include <vector>

#include "models/radio.h"
#include "nn/tensor_file.h"
#include "support/test_support.h"

namespace fibertune {
namespace {

using RadioLargeTest = testing::TempDirTest;

// HF `nvidia/C-RADIOv3-L` names and shapes (reference: openpi_eval_radio_oft.md section 3).
std::vector<std::pair<std::string, std::vector<int64_t>>> radio_l_names() {
  const std::string m = "radio_model.model.";
  std::vector<std::pair<std::string, std::vector<int64_t>>> names = {
      {m + "patch_generator.embedder.weight", {1024, 768}},   {m + "patch_generator.pos_embed", {1, 128 * 128, 1024}},
      {m + "patch_generator.cls_token.token", {8, 1024}},     {m + "reg_token", {1, 4, 1024}},
      {"radio_model.input_conditioner.norm_mean", {3, 1, 1}}, {"radio_model.input_conditioner.norm_std", {3, 1, 1}},
  };
  for (int i = 0; i < 24; ++i) {
    const std::string b = m + "blocks." + std::to_string(i) + ".";
    for (const char* norm : {"norm1", "norm2"}) {
      names.push_back({b + norm + ".weight", {1024}});
      names.push_back({b + norm + ".bias", {1024}});
    }
    names.push_back({b + "attn.qkv.weight", {3072, 1024}});
    names.push_back({b + "attn.qkv.bias", {3072}});
    names.push_back({b + "attn.proj.weight", {1024, 1024}});
    names.push_back({b + "attn.proj.bias", {1024}});
    names.push_back({b + "mlp.fc1.weight", {4096, 1024}});
    names.push_back({b + "mlp.fc1.bias", {4096}});
    names.push_back({b + "mlp.fc2.weight", {1024, 4096}});
    names.push_back({b + "mlp.fc2.bias", {1024}});
    names.push_back({b + "ls1.grandma", {1024}});
    names.push_back({b + "ls2.grandma", {1024}});
  }
  return names;
}

TEST_F(RadioLargeTest, RandomCheckpointLoadsAndEncodes) {
  torch::manual_seed(0);
  std::vector<std::pair<std::string, torch::Tensor>> tensors;
  int64_t count = 0;
  for (const auto& [name, shape] : radio_l_names()) {
    tensors.emplace_back(name, (torch::randn(shape) * 0.02).to(torch::kBFloat16));
    count += tensors.back().second.numel();
  }
  // The reference's parameter count of the checkpoint, buffers aside.
  EXPECT_EQ(count - 6, 319934464);
  tensors.emplace_back("radio_model.summary_idxs", torch::tensor({0, 1, 2}, torch::kLong));
  const auto path = dir_ / "model.safetensors";
  save_tensors(path, tensors);
  tensors.clear();

  RadioLoadReport report;
  Radio radio = load_radio(dir_, radio_options("radio-l"), &report);
  EXPECT_EQ(report.loaded, static_cast<int64_t>(radio_l_names().size()) - 1);  // reg_token ignored
  EXPECT_EQ(report.ignored, (std::vector<std::string>{"radio_model.model.reg_token", "radio_model.summary_idxs"}));
  int64_t params = 0;
  for (const auto& p : radio->parameters()) params += p.numel();
  EXPECT_EQ(params, 319934464 - 4 * 1024);

  const auto features = radio->encode(torch::rand({1, 3, 224, 224}));
  EXPECT_EQ(features.sizes(), (std::vector<int64_t>{1, 196, 1024}));
  EXPECT_TRUE(torch::isfinite(features).all().item<bool>());
}

}  // namespace
}  // namespace fibertune
