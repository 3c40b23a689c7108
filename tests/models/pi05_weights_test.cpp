// pi0.5 checkpoints in the lerobot/pi05_base layout: strict loading (every problem in one error),
// the tied embedding, LeRobot's renames and prefixes, config.json, and export round trips.
#include <gtest/gtest.h>

#include <fstream>

#include "core/error.h"
#include "pi05_support.h"
#include "support/test_support.h"

namespace fibertune {
namespace {

using testing::pi05_reference;

const std::string kLmHead = "paligemma_with_expert.paligemma.lm_head.weight";
const std::string kEmbed = "paligemma_with_expert.paligemma.model.language_model.embed_tokens.weight";
const std::string kExpertLmHead = "paligemma_with_expert.gemma_expert.lm_head.weight";

class Pi05Weights : public testing::TempDirTest {};

std::string load_error(std::map<std::string, torch::Tensor> tensors) {
  Pi05 model(pi05_config("pi05-tiny"));
  try {
    load_pi05_weights(*model, tensors);
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

bool same_parameters(Pi05& a, Pi05& b) {
  const auto pb = b->named_parameters();
  for (const auto& p : a->named_parameters()) {
    if (!torch::equal(p.value(), pb[p.key()])) return false;
  }
  return true;
}

TEST_F(Pi05Weights, ReferenceWeightsLoadByName) {
  auto model = testing::reference_pi05();
  const auto w = pi05_reference().weights();
  EXPECT_EQ(w.size(), model->named_parameters().size());  // lm_head stands for embed_tokens
  EXPECT_TRUE(torch::equal(model->language_model().embed_tokens->weight, w.at(kLmHead)));
  EXPECT_TRUE(torch::equal(model->time_mlp_out->bias, w.at("time_mlp_out.bias")));
}

TEST_F(Pi05Weights, EveryProblemIsReportedAtOnce) {
  auto w = pi05_reference().weights();
  w.erase("action_in_proj.bias");
  w.erase("paligemma_with_expert.gemma_expert.model.layers.1.mlp.up_proj.weight");
  w["paligemma_with_expert.extra.weight"] = torch::zeros({2});
  w["time_mlp_in.weight"] = torch::zeros({32, 31});
  const auto msg = load_error(w);
  EXPECT_NE(msg.find("not a pi05-tiny checkpoint"), std::string::npos) << msg;
  EXPECT_NE(msg.find("2 missing [paligemma_with_expert.gemma_expert.model.layers.1.mlp.up_proj.weight, "
                     "action_in_proj.bias]"),
            std::string::npos)
      << msg;
  EXPECT_NE(msg.find("1 unexpected [paligemma_with_expert.extra.weight]"), std::string::npos) << msg;
  EXPECT_NE(msg.find("1 mis-shaped [time_mlp_in.weight expected [32, 32] got [32, 31]]"), std::string::npos) << msg;
  EXPECT_EQ(msg.find('\n'), std::string::npos);

  auto no_embedding = pi05_reference().weights();
  no_embedding.erase(kLmHead);
  EXPECT_NE(load_error(no_embedding).find("embed_tokens.weight (or its tied " + kLmHead + ")"), std::string::npos);
}

TEST_F(Pi05Weights, LeRobotVariantsAreAcceptedAndReported) {
  // A LeRobot-saved checkpoint: "model." prefix, old time-MLP names, both embedding copies (the
  // embed_tokens one is the trained one), the expert's lm_head and pi0 leftovers.
  std::map<std::string, torch::Tensor> w;
  for (const auto& [name, t] : pi05_reference().weights()) {
    auto n = name;
    if (n.starts_with("time_mlp_")) n = "action_" + n;
    w["model." + n] = t;
  }
  const auto trained = torch::randn_like(w.at("model." + kLmHead));
  w["model." + kEmbed] = trained;
  w["model." + kExpertLmHead] = torch::zeros({768, 32});
  w["model.state_proj.weight"] = torch::zeros({32, 32});
  w["model.paligemma_with_expert.gemma_expert.model.layers.0.input_layernorm.weight"] = torch::zeros({32});
  Pi05 model(pi05_config("pi05-tiny"));
  const auto report = load_pi05_weights(*model, w);
  EXPECT_TRUE(torch::equal(model->language_model().embed_tokens->weight, trained));
  EXPECT_TRUE(torch::equal(model->time_mlp_in->weight, pi05_reference().weights().at("time_mlp_in.weight")));
  ASSERT_EQ(report.ignored.size(), 4U);
  std::string all;
  for (const auto& s : report.ignored) all += s + "\n";
  EXPECT_NE(all.find(kExpertLmHead + " (the action expert's lm_head is unused"), std::string::npos) << all;
  EXPECT_NE(all.find(kLmHead + " (tied to embed_tokens"), std::string::npos) << all;
  EXPECT_NE(all.find("state_proj.weight"), std::string::npos) << all;
  EXPECT_NE(all.find("layers.0.input_layernorm.weight (the expert's norms are adaRMS"), std::string::npos) << all;
}

TEST_F(Pi05Weights, ExportRoundTripsBitExactly) {
  auto model = testing::reference_pi05();
  const auto lm_head = torch::randn({768, 32});
  for (const auto dtype : {torch::kFloat, torch::kBFloat16}) {
    const auto dir = dir_ / (dtype == torch::kFloat ? "f32" : "bf16");
    save_pi05_lerobot(*model, dir, dtype, lm_head);
    WeightsReport report;
    auto loaded = load_pi05(dir, &report);
    EXPECT_EQ(loaded->config.name, "pi05-tiny");
    EXPECT_EQ(report.source_dtype, dtype == torch::kFloat ? "F32" : "BF16");
    ASSERT_EQ(report.ignored.size(), 1U);  // the expert lm_head
    if (dtype == torch::kFloat) {
      EXPECT_TRUE(same_parameters(model, loaded));
    } else {
      // bf16 on disk: loading widens exactly, so exporting again gives the same bytes.
      save_pi05_lerobot(*loaded, dir_ / "again", dtype, lm_head);
      const auto a = load_tensors(dir / "model.safetensors"), b = load_tensors(dir_ / "again" / "model.safetensors");
      ASSERT_EQ(a.size(), b.size());
      for (const auto& [name, t] : a) EXPECT_TRUE(torch::equal(t, b.at(name))) << name;
      EXPECT_EQ(a.at(kLmHead).scalar_type(), torch::kBFloat16);
    }
    const auto names = load_tensors(dir / "model.safetensors");
    EXPECT_TRUE(names.count(kLmHead) && names.count(kExpertLmHead) && !names.count(kEmbed));
  }
}

TEST_F(Pi05Weights, LeRobotConfigJson) {
  const auto path = dir_ / "config.json";
  std::ofstream(path) << R"({"type": "pi05", "chunk_size": 40, "n_action_steps": 40, "max_action_dim": 32,
    "paligemma_variant": "gemma_2b", "action_expert_variant": "gemma_300m", "num_inference_steps": 5})";
  const auto c = pi05_config_from_json(path);
  EXPECT_EQ(c.name, "pi05");
  EXPECT_EQ(c.chunk_size, 40);
  EXPECT_EQ(c.num_inference_steps, 5);
  EXPECT_EQ(c.language.width, 2048);
  EXPECT_EQ(c.expert.mlp, 4096);
  std::ofstream(path) << R"({"type": "pi0"})";
  try {
    pi05_config_from_json(path);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("field 'type' is \"pi0\", expected \"pi05\""), std::string::npos) << e.what();
  }
  std::ofstream(path) << R"({"type": "pi05", "paligemma_variant": "gemma_2b_lora"})";
  EXPECT_THROW(pi05_config_from_json(path), Error);
  // Sizes that would size buffers before any weight is read are bounded.
  std::ofstream(path) << R"({"type": "pi05", "max_action_dim": 100000000})";
  try {
    pi05_config_from_json(path);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(".max_action_dim: is 100000000, expected 1..1024"), std::string::npos)
        << e.what();
  }
}

// Every dimension of a config in one file: each preset round-trips through pi05_config_to_json,
// a file changes any dimension over its base, and parts that do not fit together are refused.
TEST_F(Pi05Weights, ConfigJsonGivesEveryDimension) {
  for (const auto& name : pi05_config_names()) {
    const auto c = pi05_config(name);
    const auto j = pi05_config_to_json(c);
    EXPECT_EQ(pi05_config_to_json(pi05_config_from_json(j, name)), j) << name;
  }
  auto j = pi05_config_to_json(pi05_config("pi05-tiny"));
  j["name"] = "pi05-wide";
  j["vision"]["width"] = 48;
  j["language"]["mlp"] = 96;
  j["expert"]["width"] = 24;
  j["expert"]["adarms_cond_dim"] = 24;
  j["hook_layer"] = 0;
  const auto c = pi05_config_from_json(j, "wide.json");
  EXPECT_EQ(c.name, "pi05-wide");
  EXPECT_EQ(c.vision.width, 48);
  EXPECT_EQ(c.language.mlp, 96);
  EXPECT_EQ(c.expert.width, 24);
  EXPECT_EQ(c.hook_layer, 0);
  EXPECT_EQ(c.language.width, 64);  // the rest stays pi05-tiny's
  Pi05 model(c);                    // and builds
  EXPECT_EQ(model->config.expert.adarms_cond_dim, 24);

  const auto refused = [&](const char* pointer, nlohmann::json value) {
    auto bad = j;
    bad[nlohmann::json::json_pointer(pointer)] = std::move(value);
    return testing::error_of([&] { pi05_config_from_json(bad, "wide.json"); });
  };
  EXPECT_NE(refused("/expert/depth", 2).find("expert 2/8/1/8"), std::string::npos);
  EXPECT_NE(
      refused("/vision/patch_size", 15).find("wide.json.vision: image_size 64 is not a multiple of patch_size 15"),
      std::string::npos);
  EXPECT_NE(refused("/hook_layer", 3).find("wide.json.hook_layer: is 3, expected 0..2"), std::string::npos);
  EXPECT_NE(refused("/language/width", 0).find("wide.json.language.width: is 0, expected 1..16384"), std::string::npos);
  EXPECT_NE(refused("/expert/adarms_cond_dim", 32).find("adarms_cond_dim must be 0 for the VLM"), std::string::npos);
  EXPECT_NE(refused("/language", "big").find("wide.json.language: expected an object"), std::string::npos);
}

}  // namespace
}  // namespace fibertune
