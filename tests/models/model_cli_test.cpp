// `fibertune model inspect` and `model bench-teacher`, run as a user would run them.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <torch/torch.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

#include <nlohmann/json.hpp>

#include "io/safetensors.h"
#include "nn/tensor_file.h"
#include "pi05_support.h"
#include "support/test_support.h"

namespace fibertune {
namespace {

const std::filesystem::path kRadioTiny =
    std::filesystem::path(FIBERTUNE_TEST_DATA_DIR) / "models" / "radio_tiny.safetensors";

struct CliResult {
  int exit_code;
  std::string out, err;
};

class ModelCliTest : public testing::TempDirTest {
 protected:
  CliResult run(const std::string& args) {
    const auto out = dir_ / "stdout", err = dir_ / "stderr";
    const std::string cmd =
        std::string(FIBERTUNE_CLI_PATH) + " --threads 1 " + args + " >" + out.string() + " 2>" + err.string();
    const int status = std::system(cmd.c_str());
    return {WEXITSTATUS(status), testing::read_bytes(out), testing::read_bytes(err)};
  }
  nlohmann::json inspect_json(const std::filesystem::path& path) {
    const auto r = run("model inspect --json " + path.string());
    EXPECT_EQ(r.exit_code, 0) << r.err;
    return nlohmann::json::parse(r.out);
  }
};

TEST_F(ModelCliTest, InspectRadioListsEveryTensor) {
  const auto j = inspect_json(kRadioTiny);
  EXPECT_EQ(j["architecture"], "radio");
  EXPECT_EQ(j["details"]["variant"], "radio-tiny");
  EXPECT_EQ(j["details"]["depth"], 2);
  EXPECT_EQ(j["details"]["width"], 32);
  EXPECT_EQ(j["details"]["prefix_tokens"], 4);
  const auto file = safetensors::File::open(kRadioTiny);
  ASSERT_EQ(j["tensors"].size(), file.tensors().size());
  int64_t total = 0;
  for (const auto& t : j["tensors"]) {
    const auto& info = file.at(t["name"].get<std::string>());
    EXPECT_EQ(t["dtype"], std::string(safetensors::dtype_name(info.dtype)));
    EXPECT_EQ(t["shape"].get<std::vector<int64_t>>(), info.shape);
    total += info.numel();
  }
  EXPECT_EQ(j["parameters"], total);
  EXPECT_EQ(j["files"], 1);

  const auto table = run("model inspect " + kRadioTiny.string() + " --filter ls1");
  EXPECT_EQ(table.exit_code, 0);
  EXPECT_NE(table.out.find("architecture: radio"), std::string::npos) << table.out;
  EXPECT_NE(table.out.find("radio_model.model.blocks.1.ls1.grandma"), std::string::npos);
  EXPECT_EQ(table.out.find("ls2"), std::string::npos);
  EXPECT_NE(table.out.find("(2 of 38 tensors match 'ls1')"), std::string::npos) << table.out;
}

TEST_F(ModelCliTest, InspectShardedCheckpoint) {
  const auto file = safetensors::File::open(kRadioTiny);
  std::vector<std::pair<std::string, torch::Tensor>> a, b;
  nlohmann::json map;
  for (const auto& info : file.tensors()) {
    const bool first = info.name.find("blocks.1.") == std::string::npos;
    (first ? a : b).emplace_back(info.name, to_tensor(file, info));
    map[info.name] = first ? "model-00001-of-00002.safetensors" : "model-00002-of-00002.safetensors";
  }
  save_tensors(dir_ / "model-00001-of-00002.safetensors", a);
  save_tensors(dir_ / "model-00002-of-00002.safetensors", b);
  testing::write_bytes(dir_ / "model.safetensors.index.json",
                       nlohmann::json({{"metadata", {{"total_size", 1}}}, {"weight_map", map}}).dump());
  const auto j = inspect_json(dir_);
  EXPECT_EQ(j["files"], 2);
  EXPECT_EQ(j["architecture"], "radio");
  EXPECT_EQ(j["tensors"].size(), file.tensors().size());
  for (const auto& t : j["tensors"]) EXPECT_EQ(t["file"], map[t["name"].get<std::string>()]);
}

// A pi0.5 checkpoint's characteristic names at toy sizes (pi05_lerobot.md section 2).
std::vector<std::pair<std::string, torch::Tensor>> toy_pi05(const std::string& prefix, bool pi0) {
  const std::string p = prefix + "paligemma_with_expert.";
  const std::string v = p + "paligemma.model.vision_tower.vision_model.";
  std::vector<std::pair<std::string, torch::Tensor>> t = {
      {v + "embeddings.patch_embedding.weight", torch::zeros({8, 3, 2, 2})},
      {p + "paligemma.lm_head.weight", torch::zeros({50, 16})},
      {prefix + "action_in_proj.weight", torch::zeros({12, 7})},
  };
  for (int i = 0; i < 3; ++i)
    t.push_back({v + "encoder.layers." + std::to_string(i) + ".mlp.fc1.weight", torch::zeros({4, 8})});
  for (int i = 0; i < 2; ++i) {
    const auto n = std::to_string(i);
    t.push_back(
        {p + "paligemma.model.language_model.layers." + n + ".self_attn.q_proj.weight", torch::zeros({16, 16})});
    t.push_back({p + "gemma_expert.model.layers." + n + ".self_attn.q_proj.weight", torch::zeros({16, 12})});
    if (!pi0)
      t.push_back({p + "gemma_expert.model.layers." + n + ".input_layernorm.dense.weight", torch::zeros({36, 12})});
  }
  if (pi0)
    t.push_back({prefix + "state_proj.weight", torch::zeros({12, 7})});
  else
    t.push_back({prefix + "time_mlp_in.weight", torch::zeros({12, 12})});
  return t;
}

TEST_F(ModelCliTest, InspectDetectsPi05) {
  for (const std::string prefix : {"", "model."}) {
    const auto path = dir_ / ("pi05" + prefix + "safetensors");
    save_tensors(path, toy_pi05(prefix, false));
    const auto j = inspect_json(path);
    EXPECT_EQ(j["architecture"], "pi05") << prefix;
    EXPECT_EQ(j["details"]["vision_layers"], 3);
    EXPECT_EQ(j["details"]["language_layers"], 2);
    EXPECT_EQ(j["details"]["expert_layers"], 2);
    EXPECT_EQ(j["details"]["language_width"], 16);
    EXPECT_EQ(j["details"]["expert_width"], 12);
    EXPECT_EQ(j["details"]["vocab"], 50);
    EXPECT_EQ(j["details"]["action_dim"], 7);
  }
  save_tensors(dir_ / "pi0.safetensors", toy_pi05("", true));
  const auto j = inspect_json(dir_ / "pi0.safetensors");
  EXPECT_EQ(j["architecture"], "unknown");
  EXPECT_NE(j["details"]["note"].get<std::string>().find("pi0-style"), std::string::npos);
}

TEST_F(ModelCliTest, InspectUnknownAndErrors) {
  save_tensors(dir_ / "other.safetensors", {{"encoder.weight", torch::zeros({2, 3})}});
  const auto j = inspect_json(dir_ / "other.safetensors");
  EXPECT_EQ(j["architecture"], "unknown");
  EXPECT_EQ(j["parameters"], 6);
  const auto missing = run("model inspect " + (dir_ / "absent.safetensors").string());
  EXPECT_NE(missing.exit_code, 0);
  EXPECT_NE(missing.err.find("absent.safetensors"), std::string::npos) << missing.err;
  EXPECT_EQ(std::count(missing.err.begin(), missing.err.end(), '\n'), 1) << missing.err;
}

TEST_F(ModelCliTest, BenchTeacherWritesRows) {
  const auto json = dir_ / "bench.json";
  const auto r = run("model bench-teacher --variants radio-tiny --size 32 --repeat 1 --json " + json.string());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto rows = nlohmann::json::parse(testing::read_bytes(json));
  ASSERT_EQ(rows.size(), 1u);
  EXPECT_EQ(rows[0]["variant"], "radio-tiny");
  EXPECT_EQ(rows[0]["tokens"], 16);
  EXPECT_GT(rows[0]["encode_s"].get<double>(), 0.0);
  EXPECT_GT(rows[0]["over_floor"].get<double>(), 0.0);
  const auto bad = run("model bench-teacher --variants radio-tiny --size 30");
  EXPECT_NE(bad.exit_code, 0);
  EXPECT_NE(bad.err.find("not a multiple of radio-tiny's patch size 8"), std::string::npos) << bad.err;
}

// `model dump` on the reference case of make_pi05_parity.py reproduces its outputs to float32
// precision: the velocity, the hooked tokens, the per-element loss (its mean over the real
// action dimensions is the reference's scalar loss) and 10-step sampling.
TEST_F(ModelCliTest, DumpReproducesTheParityFixture) {
  const auto& ref = testing::pi05_reference();
  std::vector<std::pair<std::string, torch::Tensor>> weights;
  for (const auto& [name, t] : ref.weights()) weights.emplace_back(name, t);
  save_tensors(dir_ / "weights.safetensors", weights);
  std::vector<std::pair<std::string, torch::Tensor>> in;
  for (const char* name : {"in.images", "in.image_masks", "in.tokens", "in.token_masks", "in.actions", "in.noise",
                           "in.time", "in.action_dim"})
    in.emplace_back(name, ref[name]);
  in.emplace_back("in.sample_noise", ref["in.noise"]);
  save_tensors(dir_ / "case.safetensors", in);
  const std::string args = "model dump --policy pi05-tiny --weights " + (dir_ / "weights.safetensors").string() +
                           " --in " + (dir_ / "case.safetensors").string() + " --hook-layer " +
                           std::to_string(ref["in.hook_layer"].item<int64_t>()) + " --hook-camera " +
                           std::to_string(ref["in.hook_camera"].item<int64_t>()) + " --out ";
  const auto r = run(args + (dir_ / "out.safetensors").string());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto out = load_tensors(dir_ / "out.safetensors");
  EXPECT_LE(testing::relative_error(out.at("out.v_t"), ref["out.v_t"]), 1e-5);
  EXPECT_LE(testing::relative_error(out.at("out.hook"), ref["out.hook"]), 1e-5);
  EXPECT_LE(testing::relative_error(out.at("out.sample_actions"), ref["out.sample.actions"]), 1e-5);
  const int64_t action_dim = ref["in.action_dim"].item<int64_t>();
  EXPECT_EQ(out.at("out.loss").sizes(), ref["out.v_t"].sizes());
  EXPECT_LE(testing::relative_error(out.at("out.loss").narrow(-1, 0, action_dim).mean(), ref["out.loss"]), 1e-5);

  // A missing or mis-shaped input is one line naming the tensor.
  in.pop_back();
  save_tensors(dir_ / "no_sample_noise.safetensors", in);
  auto bad = run("model dump --weights " + (dir_ / "weights.safetensors").string() + " --in " +
                 (dir_ / "no_sample_noise.safetensors").string() + " --out " + (dir_ / "x.safetensors").string());
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_NE(bad.err.find("missing tensor 'in.sample_noise' [B, H, A]"), std::string::npos) << bad.err;
  in.emplace_back("in.sample_noise", ref["in.noise"].narrow(1, 0, 10));
  save_tensors(dir_ / "short_noise.safetensors", in);
  bad = run("model dump --weights " + (dir_ / "weights.safetensors").string() + " --in " +
            (dir_ / "short_noise.safetensors").string() + " --out " + (dir_ / "x.safetensors").string());
  EXPECT_NE(bad.err.find("tensor 'in.sample_noise' has shape"), std::string::npos) << bad.err;
  EXPECT_FALSE(std::filesystem::exists(dir_ / "x.safetensors"));
}

}  // namespace
}  // namespace fibertune
