// PolicyModel over pi0.5 (models/policy.h, pi05_policy.h) on the tiny config: the seam's
// passes equal Pi05's on a hand-built observation, seeded initialisation, sampling mode and
// determinism, freezing, save/load round trips, construction and batch errors; and
// core/assets.h's lookup.
#include <gtest/gtest.h>

#include <cstdlib>
#include <fstream>
#include <nlohmann/json.hpp>

#include "core/assets.h"
#include "core/error.h"
#include "models/pi05_policy.h"
#include "models/pi05_prompt.h"
#include "models/pi05_weights.h"
#include "models/policy.h"
#include "nn/tensor_file.h"
#include "support/test_support.h"

namespace fibertune {
namespace {

using testing::error_of;

const std::filesystem::path kSourceAssets = std::filesystem::path(FIBERTUNE_TEST_DATA_DIR) / ".." / ".." / "assets";
const std::filesystem::path kTinyTokenizer = kSourceAssets / "tokenizer" / "tiny.model";
constexpr int64_t kStateDim = 6, kActionDim = 5;

#define EXPECT_ERROR(stmt, text)                                               \
  do {                                                                         \
    const std::string msg_ = error_of([&] { stmt; });                          \
    EXPECT_NE(msg_.find(text), std::string::npos) << "error: " << msg_;        \
    EXPECT_EQ(msg_.find('\n'), std::string::npos) << "not one line: " << msg_; \
  } while (false)

PolicyOptions tiny_options(uint64_t seed = 7) {
  PolicyOptions o;
  o.name = "pi05-tiny";
  o.init_seed = seed;
  return o;
}

// Two samples, two cameras (sample 1's second one empty), padded state and actions.
Batch tiny_batch() {
  auto gen = make_generator(11);
  const auto f32 = torch::TensorOptions().dtype(torch::kFloat);
  Batch b;
  b.images = torch::rand({2, 2, 3, 64, 64}, gen, f32) * 2 - 1;
  b.images[1][1].fill_(-1);
  b.image_masks = torch::tensor({true, true, true, false}).view({2, 2});
  b.camera_names = {"base", "wrist"};
  b.tasks = {"pick up the red block", "place_it in the\nbox "};
  b.state = torch::zeros({2, 32});
  b.state.narrow(1, 0, kStateDim).copy_(torch::rand({2, kStateDim}, gen, f32) * 2 - 1);
  b.actions = torch::zeros({2, 50, 32});
  b.actions.narrow(2, 0, kActionDim).copy_(torch::randn({2, 50, kActionDim}, gen, f32));
  b.action_is_pad = torch::zeros({2, 50}, torch::kBool);
  b.state_dim = kStateDim;
  b.action_dim = kActionDim;
  return b;
}

// The observation built by hand from the prompt module, independently of the seam.
Pi05Observation hand_built(const Batch& b, bool discrete_state = true) {
  const auto tokenizer = Tokenizer::load(kTinyTokenizer);
  const auto prompt = tokenize_pi05_prompts(tokenizer, b.tasks, b.state.narrow(1, 0, b.state_dim),
                                            {.max_length = 24, .discrete_state = discrete_state});
  return {b.images, b.image_masks, prompt.tokens, prompt.mask};
}

Pi05& pi05_of(PolicyModel& policy) { return dynamic_cast<Pi05Policy&>(policy).model(); }

bool same_parameters(torch::nn::Module& a, torch::nn::Module& b) {
  const auto pb = b.named_parameters();
  if (pb.size() != a.named_parameters().size()) return false;
  for (const auto& p : a.named_parameters()) {
    const auto* other = pb.find(p.key());
    if (other == nullptr || other->scalar_type() != p.value().scalar_type() || !torch::equal(p.value(), *other))
      return false;
  }
  return true;
}

class PolicySeam : public testing::TempDirTest {
 protected:
  void SetUp() override {
    TempDirTest::SetUp();
    if (!Tokenizer::available()) GTEST_SKIP() << "built without SentencePiece (Debian: libsentencepiece-dev)";
  }
};

TEST_F(PolicySeam, ForwardTrainEqualsPi05OnTheHandBuiltObservation) {
  auto policy = make_policy(tiny_options());
  EXPECT_EQ(policy->architecture(), "pi05");
  EXPECT_EQ(policy->config_name(), "pi05-tiny");
  EXPECT_EQ(policy->image_size(), 64);
  EXPECT_EQ(policy->max_cameras(), 2);
  EXPECT_EQ(policy->horizon(), 50);
  EXPECT_EQ(policy->max_action_dim(), 32);
  EXPECT_EQ(policy->max_state_dim(), 32);
  EXPECT_EQ(policy->device(), torch::Device(torch::kCPU));
  const auto batch = tiny_batch();
  for (const PolicyHook hook : {PolicyHook{true, -1, 0}, PolicyHook{true, 0, 1}, PolicyHook{false}}) {
    auto g1 = make_generator(3), g2 = make_generator(3);
    const auto seam = policy->forward_train(batch, hook, g1);
    const auto direct = pi05_of(*policy)->forward_train(hand_built(batch), batch.actions, kActionDim,
                                                        {hook.enabled, hook.layer, hook.camera}, g2);
    EXPECT_TRUE(torch::equal(seam.task_loss, direct.task_loss)) << hook.layer;
    EXPECT_EQ(seam.task_loss.scalar_type(), torch::kFloat);
    EXPECT_EQ(seam.task_loss.dim(), 0);
    EXPECT_TRUE(seam.task_loss.requires_grad());
    if (!hook.enabled) {
      EXPECT_FALSE(seam.hooked.defined());
      continue;
    }
    ASSERT_TRUE(seam.hooked.defined());
    EXPECT_TRUE(torch::equal(seam.hooked, direct.hooked));
    EXPECT_TRUE(seam.hooked.requires_grad());  // the objective back-propagates through it
    const auto [t, d] = policy->hook_shape(hook);
    EXPECT_EQ(seam.hooked.sizes(), torch::IntArrayRef({2, t, d}));
  }
  EXPECT_EQ(policy->hook_shape({}), std::make_pair(int64_t{16}, int64_t{64}));  // (64 / 16)^2, VLM width

  // openpi's pi05_libero prompt: no state, so the batch may carry none.
  auto options = tiny_options();
  options.discrete_state = false;
  auto no_state = make_policy(options);
  auto b = batch;
  b.state = torch::Tensor();
  b.state_dim = 0;
  auto g1 = make_generator(4), g2 = make_generator(4);
  const auto seam = no_state->forward_train(b, {}, g1);
  const auto direct = pi05_of(*no_state)->forward_train(hand_built(batch, false), b.actions, kActionDim, {}, g2);
  EXPECT_TRUE(torch::equal(seam.task_loss, direct.task_loss));
}

TEST_F(PolicySeam, RandomInitialisationIsAFunctionOfTheSeedAlone) {
  torch::manual_seed(123);
  const auto before = torch::rand({4});
  torch::manual_seed(123);
  auto a = make_policy(tiny_options(7));
  // The caller's random stream is as it was.
  EXPECT_TRUE(torch::equal(torch::rand({4}), before));
  auto b = make_policy(tiny_options(7));
  auto c = make_policy(tiny_options(8));
  EXPECT_TRUE(same_parameters(a->module(), b->module()));
  EXPECT_FALSE(same_parameters(a->module(), c->module()));
  // Documented: LibTorch's default CPU generator seeded with init_seed, then Pi05's own init.
  torch::manual_seed(7);
  Pi05 reference(pi05_config("pi05-tiny"));
  EXPECT_TRUE(same_parameters(a->module(), *reference));
}

TEST_F(PolicySeam, SampleActionsIsDeterministicAndKeepsTheModesOfTheCaller) {
  auto policy = make_policy(tiny_options());
  const auto batch = tiny_batch();
  policy->module().train();
  auto g1 = make_generator(5), g2 = make_generator(5), g3 = make_generator(6), g4 = make_generator(5);
  const auto a = policy->sample_actions(batch, g1);
  EXPECT_TRUE(policy->module().is_training());
  EXPECT_EQ(a.sizes(), torch::IntArrayRef({2, 50, 32}));
  EXPECT_EQ(a.scalar_type(), torch::kFloat);
  EXPECT_FALSE(a.requires_grad());
  EXPECT_TRUE(torch::equal(a, policy->sample_actions(batch, g2)));
  EXPECT_FALSE(torch::equal(a, policy->sample_actions(batch, g3)));
  EXPECT_TRUE(torch::equal(a, pi05_of(*policy)->sample_actions(hand_built(batch), g4)));
  // Actions are ignored, and an eval-mode caller stays in eval mode.
  auto no_actions = batch;
  no_actions.actions = torch::Tensor();
  no_actions.action_dim = 0;
  policy->module().eval();
  auto g5 = make_generator(5);
  EXPECT_TRUE(torch::equal(a, policy->sample_actions(no_actions, g5)));
  EXPECT_FALSE(policy->module().is_training());
}

TEST_F(PolicySeam, TrainableParametersFollowTheFreezeOptions) {
  const auto names = [](PolicyModel& p) {
    std::vector<std::string> out;
    for (const auto& [name, t] : p.trainable_parameters()) {
      EXPECT_TRUE(t.requires_grad()) << name;
      out.push_back(name);
    }
    return out;
  };
  const auto count = [](const std::vector<std::string>& names, const std::string& part) {
    return std::count_if(names.begin(), names.end(), [&](const auto& n) { return n.find(part) != std::string::npos; });
  };
  auto all = make_policy(tiny_options());
  const auto every = names(*all);
  EXPECT_EQ(every.size(), all->module().named_parameters().size());
  EXPECT_TRUE(std::find(every.begin(), every.end(), "action_in_proj.weight") != every.end());
  EXPECT_GT(count(every, ".vision_tower."), 0);

  auto options = tiny_options();
  options.freeze_vision_encoder = true;
  auto frozen_vision = make_policy(options);
  const auto fv = names(*frozen_vision);
  EXPECT_EQ(count(fv, ".vision_tower."), 0);
  EXPECT_GT(count(fv, ".language_model."), 0);

  options.train_expert_only = true;
  auto expert_only = make_policy(options);
  const auto eo = names(*expert_only);
  EXPECT_EQ(count(eo, "paligemma_with_expert.paligemma."), 0);
  EXPECT_GT(count(eo, "gemma_expert."), 0);
  EXPECT_EQ(count(eo, "time_mlp_in."), 2);
  EXPECT_EQ(static_cast<int64_t>(eo.size()) + count(every, "paligemma_with_expert.paligemma."),
            static_cast<int64_t>(every.size()));
}

TEST_F(PolicySeam, SavePretrainedRoundTripsBitExactlyInFloat32) {
  auto policy = make_policy(tiny_options());
  policy->save_pretrained(dir_ / "f32", std::nullopt);
  policy->save_pretrained(dir_ / "f32x", torch::kFloat);
  for (const char* sub : {"f32", "f32x"}) {
    auto options = tiny_options(99);  // the seed must not matter
    options.pretrained = dir_ / sub;
    auto loaded = make_policy(options);
    EXPECT_TRUE(same_parameters(policy->module(), loaded->module())) << sub;
    const auto batch = tiny_batch();
    auto g1 = make_generator(2), g2 = make_generator(2);
    EXPECT_TRUE(
        torch::equal(policy->forward_train(batch, {}, g1).task_loss, loaded->forward_train(batch, {}, g2).task_loss));
  }
  EXPECT_TRUE(std::filesystem::exists(dir_ / "f32" / "config.json"));
}

TEST_F(PolicySeam, SavePretrainedKeepsMixedPrecisionBitExactly) {
  auto options = tiny_options();
  options.dtype = "bfloat16";
  auto policy = make_policy(options);
  policy->save_pretrained(dir_ / "mixed", std::nullopt);
  // LeRobot's float32 keep-list stays float32 on disk, the rest is bf16.
  const auto stored = load_tensors(dir_ / "mixed" / "model.safetensors");
  EXPECT_EQ(stored.at("action_out_proj.weight").scalar_type(), torch::kFloat);
  EXPECT_EQ(
      stored.at("paligemma_with_expert.paligemma.model.vision_tower.vision_model.embeddings.patch_embedding.weight")
          .scalar_type(),
      torch::kFloat);
  EXPECT_EQ(stored.at("action_in_proj.weight").scalar_type(), torch::kBFloat16);
  EXPECT_EQ(stored.at("paligemma_with_expert.paligemma.lm_head.weight").scalar_type(), torch::kBFloat16);
  std::ifstream in(dir_ / "mixed" / "config.json");
  EXPECT_EQ(nlohmann::json::parse(in).at("dtype"), "bfloat16");

  options.pretrained = dir_ / "mixed";
  auto loaded = make_policy(options);
  EXPECT_TRUE(same_parameters(policy->module(), loaded->module()));
  // A float32 checkpoint loaded as bfloat16: LeRobot's float32 modules keep every bit (they are
  // not rounded through bf16 on the way), the rest is rounded once.
  auto f32 = make_policy(tiny_options());
  f32->save_pretrained(dir_ / "f32", std::nullopt);
  options.pretrained = dir_ / "f32";
  auto narrowed = make_policy(options);
  const auto source = f32->module().named_parameters();
  int64_t kept = 0;
  for (const auto& p : narrowed->module().named_parameters()) {
    const auto& src = source[p.key()];
    if (p.value().scalar_type() == torch::kFloat) {
      EXPECT_TRUE(torch::equal(p.value(), src)) << p.key();
      ++kept;
    } else {
      EXPECT_TRUE(torch::equal(p.value(), src.to(torch::kBFloat16))) << p.key();
    }
  }
  EXPECT_GT(kept, 10);
  const auto keep = narrowed->module().named_parameters()["action_out_proj.weight"];
  EXPECT_FALSE(torch::equal(keep, keep.to(torch::kBFloat16).to(torch::kFloat)));  // not bf16-representable
  // Converting on save narrows everything.
  policy->save_pretrained(dir_ / "bf16", torch::kBFloat16);
  EXPECT_EQ(load_tensors(dir_ / "bf16" / "model.safetensors").at("action_out_proj.weight").scalar_type(),
            torch::kBFloat16);
  EXPECT_ERROR(policy->save_pretrained(dir_ / "f16", torch::kHalf), "export dtype must be F32 or BF16");
}

TEST_F(PolicySeam, ConstructionErrorsAreClear) {
  auto options = tiny_options();
  options.name = "pi0";
  EXPECT_ERROR(make_policy(options), "policy.name: unknown policy 'pi0' (known: pi05, pi05-tiny, pi05-mini)");

  // A full-size pi05 checkpoint folder (config.json alone: the variant is checked first).
  std::filesystem::create_directories(dir_ / "pi05_base");
  std::ofstream(dir_ / "pi05_base" / "config.json") << R"({"type": "pi05", "chunk_size": 50})";
  options = tiny_options();
  options.pretrained = dir_ / "pi05_base";
  EXPECT_ERROR(make_policy(options), "config.json: a pi05 checkpoint, but policy.name is pi05-tiny");
  options.pretrained = dir_ / "absent";
  EXPECT_ERROR(make_policy(options), "is not a directory");

  options = tiny_options();
  options.name = "pi05";
  EXPECT_ERROR(make_policy(options), "policy.tokenizer: pi05 needs PaliGemma's SentencePiece tokenizer");
  options = tiny_options();
  options.tokenizer = dir_ / "missing.model";
  EXPECT_ERROR(make_policy(options), "missing.model");
  options = tiny_options();
  options.dtype = "float16";
  EXPECT_ERROR(make_policy(options), "policy.dtype 'float16' is not supported");
}

TEST_F(PolicySeam, BatchErrorsNameTheTensor) {
  auto policy = make_policy(tiny_options());
  const auto expect_batch_error = [&](const std::function<void(Batch&)>& edit, const std::string& text,
                                      const PolicyHook& hook = {}) {
    auto b = tiny_batch();
    edit(b);
    auto gen = make_generator(0);
    EXPECT_ERROR(policy->forward_train(b, hook, gen), text);
  };
  expect_batch_error([](Batch& b) { b.images = b.images.narrow(3, 0, 32); },
                     "batch.images must be float [B, C, 3, 64, 64] with 1 <= C <= 2, got Float [2, 2, 3, 32, 64]");
  expect_batch_error(
      [](Batch& b) {
        b.images = torch::cat({b.images, b.images.narrow(1, 0, 1)}, 1);
      },
      "batch.images must be float");
  expect_batch_error([](Batch& b) { b.images = b.images.to(torch::kByte); }, "batch.images must be float");
  expect_batch_error([](Batch& b) { b.image_masks = b.image_masks.to(torch::kFloat); },
                     "batch.image_masks must be bool [2, 2], got Float [2, 2]");
  expect_batch_error([](Batch& b) { b.tasks.pop_back(); }, "batch.tasks has 1 entries for 2 images");
  expect_batch_error([](Batch& b) { b.state = b.state[0]; }, "batch.state must be float [2, Ds], got [32]");
  expect_batch_error([](Batch& b) { b.state_dim = 0; }, "batch.state_dim 0 outside [1, 32]");
  expect_batch_error([](Batch& b) { b.state = b.state.narrow(1, 0, 4); }, "batch.state_dim 6 outside [1, 4]");
  expect_batch_error([](Batch& b) { b.actions = b.actions.narrow(1, 0, 10); },
                     "batch.actions must be float [2, 50, 32] (normalised, zero-padded), got [2, 10, 32]");
  expect_batch_error([](Batch& b) { b.action_dim = 33; }, "batch.action_dim 33 outside [1, 32]");
  expect_batch_error([](Batch&) {}, "hook layer 3 outside [-1, 3)", {true, 3, 0});
  expect_batch_error([](Batch&) {}, "hook camera 2 outside [0, 2)", {true, -1, 2});
  EXPECT_ERROR(policy->hook_shape({true, -2, 0}), "hook layer -2");
  // Sampling validates the observation parts and leaves the mode alone on failure.
  auto b = tiny_batch();
  b.image_masks = torch::Tensor();
  auto gen = make_generator(0);
  policy->module().train();
  EXPECT_ERROR(policy->sample_actions(b, gen), "batch.image_masks must be bool [2, 2], got undefined");
  EXPECT_TRUE(policy->module().is_training());
}

// ---------------------------------------------------------------------------------------------
// core/assets.h

// Sets FIBERTUNE_ASSETS (or unsets it for an empty value) and restores the previous value.
class ScopedAssetsEnv {
 public:
  explicit ScopedAssetsEnv(const std::string& value) {
    if (const char* old = std::getenv(kAssetsEnv)) saved_ = old;
    if (value.empty()) {
      ::unsetenv(kAssetsEnv);
    } else {
      ::setenv(kAssetsEnv, value.c_str(), 1);
    }
  }
  ~ScopedAssetsEnv() {
    if (saved_) {
      ::setenv(kAssetsEnv, saved_->c_str(), 1);
    } else {
      ::unsetenv(kAssetsEnv);
    }
  }

 private:
  std::optional<std::string> saved_;
};

using Assets = testing::TempDirTest;

TEST_F(Assets, SourceTreeWhenTheVariableIsUnset) {
  const ScopedAssetsEnv env("");
  const auto path = asset_path("tokenizer/tiny.model");
  EXPECT_TRUE(std::filesystem::equivalent(path, kTinyTokenizer)) << path;
  EXPECT_TRUE(std::filesystem::equivalent(assets_dir(), kSourceAssets));
  EXPECT_ERROR(asset_path("tokenizer/huge.model"),
               "asset 'tokenizer/huge.model' not found in the source tree's assets ");
  EXPECT_ERROR(asset_path("tokenizer/huge.model"), "FIBERTUNE_ASSETS is unset");
  EXPECT_ERROR(asset_path("tokenizer"), "not found");  // a folder is not an asset file
}

TEST_F(Assets, TheVariableWinsAndDoesNotFallBack) {
  std::filesystem::create_directories(dir_ / "tokenizer");
  std::ofstream(dir_ / "tokenizer" / "tiny.model") << "copy";
  const ScopedAssetsEnv env(dir_.string());
  EXPECT_EQ(assets_dir(), dir_);
  EXPECT_EQ(asset_path("tokenizer/tiny.model"), dir_ / "tokenizer" / "tiny.model");
  // sim/ exists in the source tree but not here: no silent fallback; both places named.
  const auto msg = error_of([] { asset_path("sim/so101_pickplace.xml"); });
  EXPECT_NE(msg.find("not found in FIBERTUNE_ASSETS=" + dir_.string()), std::string::npos) << msg;
  EXPECT_NE(msg.find("the source tree's assets "), std::string::npos) << msg;
  EXPECT_NE(msg.find("/assets are used when FIBERTUNE_ASSETS is unset"), std::string::npos) << msg;
  EXPECT_ERROR(asset_path("/etc/passwd"), "must be relative");
  EXPECT_ERROR(asset_path("../CMakeLists.txt"), "must not leave the assets folder");
  EXPECT_ERROR(asset_path(""), "must be relative");
}

}  // namespace
}  // namespace fibertune
