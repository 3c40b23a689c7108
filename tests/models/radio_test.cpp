// RADIO teacher: parity with the independent reference dump (make_radio_parity.py), the loader's
// layouts, dtypes and error reporting, and the frozen-teacher contract.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <filesystem>
#include <fstream>
#include <string>

#include "core/error.h"
#include "io/safetensors.h"
#include "models/radio.h"
#include "nn/tensor_file.h"
#include "support/test_support.h"

namespace fibertune {
namespace {

using testing::error_of;

const std::filesystem::path kFixtures = std::filesystem::path(FIBERTUNE_TEST_DATA_DIR) / "models";
const auto kWeights = kFixtures / "radio_tiny.safetensors";
const auto kParity = kFixtures / "radio_tiny_parity.safetensors";

// ||a - b|| / ||b||, in float64.
double rel_err(const torch::Tensor& a, const torch::Tensor& b) {
  EXPECT_EQ(a.sizes(), b.sizes());
  if (a.sizes() != b.sizes()) return 1e9;
  const auto d = a.to(torch::kDouble) - b.to(torch::kDouble);
  return d.norm().item<double>() / std::max(b.to(torch::kDouble).norm().item<double>(), 1e-30);
}

using RadioTest = testing::TempDirTest;

TEST(RadioOptions, NamedVariants) {
  const auto l = radio_options("radio-l");
  EXPECT_EQ(l.width, 1024);
  EXPECT_EQ(l.depth, 24);
  EXPECT_EQ(l.heads, 16);
  EXPECT_EQ(l.mlp_dim, 4096);
  EXPECT_EQ(l.patch_size, 16);
  EXPECT_EQ(l.pos_grid, 128);
  EXPECT_EQ(l.num_prefix_tokens(), 8);
  EXPECT_NE(error_of([] { radio_options("radio-xl"); }).find("radio-l, radio-tiny"), std::string::npos);
}

TEST(Radio, ParityWithReferenceDump) {
  RadioLoadReport report;
  Radio radio = load_radio(kWeights, radio_options("radio-tiny"), &report);
  EXPECT_EQ(report.layout, RadioLayout::kHuggingFace);
  EXPECT_TRUE(radio->options().feature_normalizer);  // detected from the checkpoint
  EXPECT_FALSE(radio->options().final_norm);
  EXPECT_EQ(report.ignored.size(), 3u);  // summary_idxs, reg_token, the adaptor tensor
  const auto dump = load_tensors(kParity);

  RadioTrace trace;
  const auto features = radio->encode(dump.at("in.a"), &trace);
  for (const char* name : {"conditioned", "patch_embed", "pos_embed", "tokens", "block.0", "block.1"}) {
    ASSERT_TRUE(trace.count(name)) << name;
    EXPECT_LE(rel_err(trace.at(name), dump.at(std::string("a.") + name)), 1e-5) << name;
  }
  EXPECT_LE(rel_err(features, dump.at("a.features")), 1e-5);
  EXPECT_EQ(features.sizes(), (std::vector<int64_t>{2, 4 * 6, 32}));
  // The stored grid unchanged (8 x 8 patches) and resized up (10 x 6).
  EXPECT_LE(rel_err(radio->encode(dump.at("in.b")), dump.at("b.features")), 1e-5);
  EXPECT_LE(rel_err(radio->encode(dump.at("in.c")), dump.at("c.features")), 1e-5);
  EXPECT_EQ(radio->num_tokens(80, 48), 60);
}

TEST(Radio, PositionEmbeddingWindows) {
  Radio radio(radio_options("radio-tiny"));
  const auto& gen = radio->model->patch_generator;
  // The stored grid as is at its own size.
  EXPECT_TRUE(torch::equal(gen->position_embedding(8, 8), gen->pos_embed));
  // A window of a square resize: 4 x 6 is the top-left of the 6 x 6 resize, 6 x 4 likewise.
  const auto square = gen->position_embedding(6, 6).reshape({6, 6, -1});
  EXPECT_TRUE(torch::allclose(gen->position_embedding(4, 6).reshape({4, 6, -1}), square.slice(0, 0, 4)));
  EXPECT_TRUE(torch::allclose(gen->position_embedding(6, 4).reshape({6, 4, -1}), square.slice(1, 0, 4)));
  // Only 8-row inputs of width < 8 see the unresized grid's left columns.
  const auto stored = gen->pos_embed.reshape({8, 8, -1});
  EXPECT_TRUE(torch::allclose(gen->position_embedding(8, 3).reshape({8, 3, -1}), stored.slice(1, 0, 3)));
}

TEST(Radio, FrozenAndInEvalMode) {
  Radio radio(radio_options("radio-tiny"));
  EXPECT_FALSE(radio->is_training());
  for (const auto& p : radio->parameters()) EXPECT_FALSE(p.requires_grad());
  const auto images = torch::rand({1, 3, 16, 16}, torch::requires_grad());
  const auto features = radio->encode(images);
  EXPECT_FALSE(features.requires_grad());
  EXPECT_EQ(features.sizes(), (std::vector<int64_t>{1, 4, 32}));
}

TEST(Radio, RejectsBadImages) {
  Radio radio(radio_options("radio-tiny"));
  EXPECT_NE(error_of([&] { radio->encode(torch::rand({1, 4, 16, 16})); }).find("[B, 3, H, W]"), std::string::npos);
  EXPECT_NE(error_of([&] {
              radio->encode(torch::rand({1, 3, 16, 20}));
            }).find("multiples of the patch size 8"),
            std::string::npos);
  EXPECT_NE(error_of([&] {
              radio->encode(torch::ones({1, 3, 16, 16}, torch::kByte));
            }).find("float"),
            std::string::npos);
}

// Rewrites the fixture checkpoint through `edit` (name -> tensor, in file order) into `path`.
void rewrite(const std::filesystem::path& path,
             const std::function<void(std::vector<std::pair<std::string, torch::Tensor>>&)>& edit) {
  const auto file = safetensors::File::open(kWeights);
  std::vector<std::pair<std::string, torch::Tensor>> tensors;
  for (const auto& info : file.tensors()) tensors.emplace_back(info.name, to_tensor(file, info));
  edit(tensors);
  save_tensors(path, tensors);
}

TEST_F(RadioTest, Bf16CheckpointEqualsRoundedWeights) {
  const auto path = dir_ / "bf16.safetensors";
  rewrite(path, [](auto& tensors) {
    for (auto& [name, t] : tensors)
      if (t.is_floating_point()) t = t.to(torch::kBFloat16);
  });
  Radio from_bf16 = load_radio(path, radio_options("radio-tiny"));
  Radio rounded = load_radio(kWeights, radio_options("radio-tiny"));
  {
    torch::NoGradGuard no_grad;
    for (auto& p : rounded->parameters()) p.copy_(p.to(torch::kBFloat16));
    for (auto& b : rounded->buffers()) b.copy_(b.to(torch::kBFloat16));
  }
  const auto images = torch::rand({1, 3, 32, 48});
  EXPECT_TRUE(torch::equal(from_bf16->encode(images), rounded->encode(images)));
}

TEST_F(RadioTest, TorchHubLayoutAndGammaAlias) {
  const auto path = dir_ / "hub.safetensors";
  rewrite(path, [](auto& tensors) {
    for (auto& [name, t] : tensors) {
      const auto replace_prefix = [&](const std::string& from, const std::string& to) {
        if (name.starts_with(from)) name = to + name.substr(from.size());
      };
      replace_prefix("radio_model.model.", "base_model.");
      replace_prefix("radio_model.feature_normalizer.", "_feature_normalizer.");
      replace_prefix("radio_model.adaptors.clip.", "_heads.0.");
      replace_prefix("radio_model.", "");
      const auto pos = name.find(".grandma");
      if (pos != std::string::npos) name = name.substr(0, pos) + ".gamma";
    }
  });
  RadioLoadReport report;
  Radio hub = load_radio(path, radio_options("radio-tiny"), &report);
  EXPECT_EQ(report.layout, RadioLayout::kTorchHub);
  EXPECT_EQ(report.ignored.size(), 3u);
  const auto dump = load_tensors(kParity);
  EXPECT_LE(rel_err(hub->encode(dump.at("in.a")), dump.at("a.features")), 1e-5);
}

TEST_F(RadioTest, ShardedCheckpoint) {
  const auto file = safetensors::File::open(kWeights);
  std::vector<std::pair<std::string, torch::Tensor>> first, second;
  std::string weight_map;
  for (const auto& info : file.tensors()) {
    const bool in_first = info.name.find("blocks.1.") == std::string::npos;
    (in_first ? first : second).emplace_back(info.name, to_tensor(file, info));
    weight_map += std::string(weight_map.empty() ? "" : ",") + "\"" + info.name + "\":\"" +
                  (in_first ? "a.safetensors" : "b.safetensors") + "\"";
  }
  save_tensors(dir_ / "a.safetensors", first);
  save_tensors(dir_ / "b.safetensors", second);
  testing::write_bytes(dir_ / "model.safetensors.index.json", "{\"metadata\":{},\"weight_map\":{" + weight_map + "}}");
  Radio radio = load_radio(dir_, radio_options("radio-tiny"));
  const auto dump = load_tensors(kParity);
  EXPECT_LE(rel_err(radio->encode(dump.at("in.a")), dump.at("a.features")), 1e-5);
}

TEST_F(RadioTest, OneErrorNamesEveryMismatch) {
  const auto path = dir_ / "broken.safetensors";
  rewrite(path, [](auto& tensors) {
    std::erase_if(tensors, [](const auto& item) { return item.first == "radio_model.model.blocks.1.mlp.fc2.bias"; });
    for (auto& [name, t] : tensors)
      if (name == "radio_model.model.blocks.0.attn.qkv.weight") t = torch::zeros({96, 31});
    tensors.emplace_back("radio_model.model.blocks.0.attn.q_norm.weight", torch::ones({8}));
  });
  const auto message = error_of([&] { load_radio(path, radio_options("radio-tiny")); });
  EXPECT_NE(message.find(path.string()), std::string::npos) << message;
  EXPECT_NE(message.find("missing: model.blocks.1.mlp.fc2.bias"), std::string::npos) << message;
  EXPECT_NE(message.find("unexpected: radio_model.model.blocks.0.attn.q_norm.weight"), std::string::npos) << message;
  EXPECT_NE(message.find("wrong shape: radio_model.model.blocks.0.attn.qkv.weight [96, 31] (expected [96, 32])"),
            std::string::npos)
      << message;
  EXPECT_EQ(message.find('\n'), std::string::npos);
  // The wrong variant for the file: every block-1 name of a depth-1 model is unexpected.
  auto shallow = radio_options("radio-tiny");
  shallow.depth = 1;
  const auto depth_message = error_of([&] { load_radio(kWeights, shallow); });
  EXPECT_NE(depth_message.find("unexpected: radio_model.model.blocks.1."), std::string::npos) << depth_message;
  // Not a RADIO checkpoint at all.
  save_tensors(dir_ / "other.safetensors", {{"vision.weight", torch::ones({2})}});
  EXPECT_NE(
      error_of([&] { load_radio(dir_ / "other.safetensors", radio_options("radio-tiny")); }).find("no RADIO tensors"),
      std::string::npos);
}

}  // namespace
}  // namespace fibertune
