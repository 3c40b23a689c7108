// Slow pi0.5 checks (label `slow`): the tiny twin overfits one batch with fresh flow draws, and a
// randomly initialised full-size pi05 written in the lerobot/pi05_base layout (bf16) loads
// strictly, trains its action expert for one step with the hook and samples once; and the full
// pi05 in LeRobot's mixed precision goes through a training checkpoint and `fibertune export`
// bit-exactly.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <set>

#include "core/assets.h"
#include "models/policy.h"
#include "pi05_support.h"
#include "support/test_support.h"
#include "train/checkpoint.h"

namespace fibertune {
namespace {

TEST(Pi05Slow, TinyOverfitsOneBatch) {
  torch::manual_seed(0);
  const auto& ref = testing::pi05_reference();
  auto model = testing::reference_pi05();
  const auto obs = ref.observation();
  // A smooth chunk (a ramp per dim), the kind of target a real policy fits.
  const auto steps = torch::linspace(-1, 1, 50).view({1, 50, 1});
  auto actions = torch::zeros({2, 50, 32});
  actions.narrow(2, 0, 7).copy_(steps * torch::linspace(0.5, 1.5, 7).view({1, 1, 7}) *
                                torch::tensor({1.0F, -1.0F}).view({2, 1, 1}));
  torch::optim::AdamW opt(model->parameters(), torch::optim::AdamWOptions(3e-3).weight_decay(0.01));
  auto gen = make_generator(1);
  constexpr int kSteps = 300;
  double first = 0, last = 0;
  for (int i = 0; i < kSteps; ++i) {
    const auto out = model->forward_train(obs, actions, 7, {false}, gen);
    opt.zero_grad();
    out.task_loss.backward();
    opt.step();
    const double loss = out.task_loss.item<double>();
    if (i < 20) first += loss / 20;
    if (i >= kSteps - 20) last += loss / 20;
  }
  EXPECT_LT(last, 0.25 * first) << "mean loss of the first 20 steps " << first << ", last 20 " << last;

  auto g1 = make_generator(5), g2 = make_generator(5);
  const auto sampled = model->sample_actions(obs, g1);
  EXPECT_TRUE(torch::equal(sampled, model->sample_actions(obs, g2)));
  const auto err = (sampled.narrow(2, 0, 7) - actions.narrow(2, 0, 7)).pow(2).mean().item<double>();
  const auto scale = actions.narrow(2, 0, 7).pow(2).mean().item<double>();
  EXPECT_LT(err, 0.5 * scale) << "sampled chunk mse " << err << " vs signal " << scale;
}

// MemAvailable from /proc/meminfo in GiB (0 if unknown).
double available_gib() {
  std::ifstream in("/proc/meminfo");
  std::string key;
  double kib = 0;
  while (in >> key) {
    if (key == "MemAvailable:") {
      in >> kib;
      break;
    }
    in.ignore(1 << 10, '\n');
  }
  return kib / (1024.0 * 1024.0);
}

class Pi05Full : public testing::TempDirTest {};

// On the CPU this needs about 18 GiB (a float32 model plus the mapped bf16 checkpoint) and a
// few minutes of compute; the parameter counts are checked against pi05_lerobot.md section 2.
TEST_F(Pi05Full, RandomCheckpointLoadsTrainsTheExpertAndSamples) {
  const double gib = available_gib();
  if (gib < 19.0) GTEST_SKIP() << "needs about 19 GiB of available memory for the full pi05, have " << gib;
  const auto dir = dir_ / "pi05_random";
  {
    Pi05 model(pi05_config("pi05"));
    model->to(torch::kBFloat16);  // in place, one tensor at a time: the float32 copy goes away
    const auto expert_lm_head = (torch::randn({257152, 1024}) * 0.02).to(torch::kBFloat16);
    save_pi05_lerobot(*model, dir, torch::kBFloat16, expert_lm_head);
  }
  {
    // The file against the reference's key table and counts.
    const auto file = safetensors::File::open(dir / "model.safetensors");
    std::map<std::string, double> millions;
    for (const auto& t : file.tensors()) {
      EXPECT_EQ(t.dtype, safetensors::DType::kBF16) << t.name;
      std::string part = "heads";
      if (t.name.find("vision_tower") != std::string::npos)
        part = "siglip";
      else if (t.name.find("multi_modal_projector") != std::string::npos)
        part = "projector";
      else if (t.name.find("paligemma.lm_head") != std::string::npos)
        part = "embedding";
      else if (t.name.find("language_model") != std::string::npos)
        part = "gemma";
      else if (t.name.find("gemma_expert.lm_head") != std::string::npos)
        part = "expert_lm_head";
      else if (t.name.find("gemma_expert") != std::string::npos)
        part = "expert";
      millions[part] += static_cast<double>(t.numel()) / 1e6;
    }
    EXPECT_NEAR(millions["siglip"], 412.4, 0.1);
    EXPECT_NEAR(millions["projector"], 2.4, 0.1);
    EXPECT_NEAR(millions["gemma"] + millions["embedding"], 2508.5, 0.1);
    EXPECT_NEAR(millions["embedding"], 526.6, 0.1);
    // 18 layers x 23.6M + the final-norm dense 3.1M: section 2's 427.9M includes that dense (its
    // "113M adaRMS denses" are the 36 per-layer ones).
    EXPECT_NEAR(millions["expert"], 427.9, 0.1);
    EXPECT_NEAR(millions["expert_lm_head"], 263.3, 0.1);
    EXPECT_NEAR(millions["heads"], 2.2, 0.1);
    const auto shape = [&](const std::string& name) { return file.at(name).shape; };
    const std::string lm = "paligemma_with_expert.paligemma.model.language_model.layers.17.";
    const std::string ex = "paligemma_with_expert.gemma_expert.model.layers.17.";
    EXPECT_EQ(shape(lm + "self_attn.k_proj.weight"), (std::vector<int64_t>{256, 2048}));
    EXPECT_EQ(shape(lm + "mlp.gate_proj.weight"), (std::vector<int64_t>{16384, 2048}));
    EXPECT_EQ(shape(ex + "self_attn.q_proj.weight"), (std::vector<int64_t>{2048, 1024}));
    EXPECT_EQ(shape(ex + "self_attn.o_proj.weight"), (std::vector<int64_t>{1024, 2048}));
    EXPECT_EQ(shape(ex + "post_attention_layernorm.dense.weight"), (std::vector<int64_t>{3072, 1024}));
    EXPECT_EQ(
        shape("paligemma_with_expert.paligemma.model.vision_tower.vision_model.embeddings.patch_embedding.weight"),
        (std::vector<int64_t>{1152, 3, 14, 14}));
    EXPECT_EQ(shape("paligemma_with_expert.paligemma.lm_head.weight"), (std::vector<int64_t>{257152, 2048}));
  }
  WeightsReport report;
  auto model = load_pi05(dir, &report);  // throws on any missing / unexpected / mis-shaped name
  EXPECT_EQ(report.source_dtype, "BF16");
  ASSERT_EQ(report.ignored.size(), 1U);
  EXPECT_NE(report.ignored[0].find("gemma_expert.lm_head"), std::string::npos);
  model->set_frozen(/*freeze_vision_encoder=*/false, /*train_expert_only=*/true);

  // Batch 1: three camera slots (the last empty), 200 prompt slots with 40 used.
  auto gen = make_generator(11);
  Pi05Observation obs;
  obs.images = torch::rand({1, 3, 3, 224, 224}, gen) * 2 - 1;
  obs.images[0][2].fill_(-1);
  obs.image_masks = torch::tensor({true, true, false}).view({1, 3});
  obs.tokens = torch::randint(3, 257152, {1, 200}, gen);
  obs.token_masks = torch::arange(200).lt(40).view({1, 200});
  const auto actions = torch::randn({1, 50, 32}, gen);
  const auto out = model->forward_train(obs, actions, 7, {true, 8, 0}, gen);
  EXPECT_EQ(out.hooked.sizes(), torch::IntArrayRef({1, 256, 2048}));
  ASSERT_TRUE(std::isfinite(out.task_loss.item<double>()));
  out.task_loss.backward();
  // A fresh adaRMS dense is zero, so every residual gate is 0: the gates' denses and the heads get
  // gradient, the gated branches (q/k/v/o, MLP) get exactly zero until the gates open.
  for (const auto* p :
       {&model->expert().layer(0).input_layernorm->dense->weight,
        &model->expert().layer(17).post_attention_layernorm->dense->weight, &model->expert().norm->dense->weight,
        &model->action_in_proj->weight, &model->action_out_proj->weight}) {
    ASSERT_TRUE(p->grad().defined());
    EXPECT_TRUE(torch::isfinite(p->grad()).all().item<bool>());
    EXPECT_GT(p->grad().abs().max().item<double>(), 0.0);
  }
  const auto& q = model->expert().layer(0).self_attn->q_proj->weight;
  ASSERT_TRUE(q.grad().defined());
  EXPECT_EQ(q.grad().abs().max().item<double>(), 0.0);
  EXPECT_FALSE(model->language_model().layer(0).self_attn->q_proj->weight.grad().defined());

  const auto sampled = model->sample_actions(obs, gen);
  EXPECT_EQ(sampled.sizes(), torch::IntArrayRef({1, 50, 32}));
  EXPECT_TRUE(torch::isfinite(sampled).all().item<bool>());
}

// A checkpoint of the full pi05 in LeRobot's mixed precision (bf16 with the float32 keep-list),
// exported with --dtype keep: the export holds the checkpoint's tensors byte for byte and
// reloads through load_pi05 to exactly their values. On the CPU, one process at a time holds
// the float32 model (13 GiB, while it is built or reloaded) plus a mapped 7 GiB checkpoint
// (clean file pages), about 7 minutes on 2 cores; about 15 GB go to the temporary directory.
TEST_F(Pi05Full, CheckpointExportsBitExactly) {
  const double gib = available_gib();
  if (gib < 19.0) GTEST_SKIP() << "needs about 19 GiB of available memory for the full pi05, have " << gib;
  const auto run = dir_ / "run";
  const auto out = dir_ / "export";
  {
    PolicyProcessor processor;
    processor.policy.name = "pi05";
    processor.policy.init_seed = 3;
    processor.policy.dtype = "bfloat16";
    // Export never tokenizes; PaliGemma's tokenizer is not shipped, the tiny one fits any vocabulary.
    processor.policy.tokenizer = asset_path("tokenizer/tiny.model");
    processor.cameras = {{"base_0_rgb", "observation.images.front"}};
    processor.image_size = 224;
    processor.state_dim = processor.action_dim = 6;
    auto policy = make_policy(processor.policy);
    const std::map<std::string, torch::Tensor> optimizer = {{"step", torch::tensor(1, torch::kLong)}};
    CheckpointWrite what;
    what.policy = policy.get();
    what.processor = &processor;
    what.optimizer = &optimizer;
    what.progress.step = 1;
    write_checkpoint(run, what, 1);
  }  // the policy is freed before the export process starts
  const std::string cmd = std::string(FIBERTUNE_CLI_PATH) + " export --checkpoint " + run.string() + " --out " +
                          out.string() + " --dtype keep >" + (dir_ / "stdout").string() + " 2>" +
                          (dir_ / "stderr").string();
  const int status = std::system(cmd.c_str());
  ASSERT_EQ(WEXITSTATUS(status), 0) << testing::read_bytes(dir_ / "stderr");

  {
    const auto source =
        safetensors::File::open(run / "checkpoints" / "last" / "pretrained_model" / "model.safetensors");
    const auto exported = safetensors::File::open(out / "model.safetensors");
    ASSERT_EQ(source.tensors().size(), exported.tensors().size());
    std::set<safetensors::DType> dtypes;
    for (const auto& t : source.tensors()) {
      const auto* u = exported.find(t.name);
      ASSERT_NE(u, nullptr) << t.name;
      EXPECT_EQ(t.dtype, u->dtype) << t.name;
      EXPECT_EQ(t.shape, u->shape) << t.name;
      const auto a = source.bytes(t), b = exported.bytes(*u);
      EXPECT_TRUE(a.size() == b.size() && std::equal(a.begin(), a.end(), b.begin())) << t.name;
      dtypes.insert(t.dtype);
    }
    EXPECT_EQ(dtypes, (std::set<safetensors::DType>{safetensors::DType::kF32, safetensors::DType::kBF16}));
  }  // unmapped: the reload below needs the memory

  // The export's bytes are the checkpoint's (above); its reload holds exactly their values.
  auto model = load_pi05(out);  // strict: every name and shape
  const auto exported = safetensors::File::open(out / "model.safetensors");
  int64_t compared = 0;
  for (const auto& [name, tensor] : pi05_checkpoint_tensors(*model)) {
    const auto& info = exported.at(name);
    EXPECT_TRUE(torch::equal(tensor, to_tensor(exported, info, /*copy=*/false).to(torch::kFloat))) << name;
    ++compared;
  }
  EXPECT_EQ(compared, static_cast<int64_t>(exported.tensors().size()));
}

}  // namespace
}  // namespace fibertune
