// A trained checkpoint behind the evaluation seam (eval/model_policy.h): one recorded episode,
// a random pi05-tiny written with write_checkpoint under the processor built from that
// dataset, then
//   - the Batch ModelPolicy builds from a replayed env observation equals what the training
//     Loader yields for that frame (state exactly, images within the video codec's error);
//   - actions are [H, action_dim], finite, the unnormalised policy output, and a pure function
//     of (episode seed, call index);
//   - `fibertune eval --checkpoint` runs and reports, and refuses bad invocations in one line.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <torch/torch.h>

#include <ATen/CPUGeneratorImpl.h>

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/error.h"
#include "data/image_transforms.h"
#include "data/lerobot/dataset.h"
#include "data/loader.h"
#include "eval/features.h"
#include "eval/model_policy.h"
#include "models/tokenizer.h"
#include "sim/expert.h"
#include "sim/pickplace_env.h"
#include "sim/recorder.h"
#include "support/test_support.h"
#include "train/checkpoint.h"

namespace fibertune::eval {
namespace {

namespace fs = std::filesystem;

constexpr int kImageSide = 80;  // recorded and rendered size; pi05-tiny takes 64, so it resizes
constexpr uint64_t kRecordSeed = 11;

sim::PickPlaceOptions env_options() {
  sim::PickPlaceOptions o;
  o.scene.image_width = o.scene.image_height = kImageSide;
  return o;
}

// One dataset, processor and checkpoint for the whole suite (recording and encoding dominate).
struct Shared {
  fs::path root;
  fs::path dataset;
  fs::path run;
  PolicyProcessor processor;
  StatsTable stats;
};
Shared* g_shared = nullptr;

class ModelPolicyTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    if (!Tokenizer::available()) return;  // each test skips
    g_shared = new Shared;
    auto& s = *g_shared;
    s.root = fs::temp_directory_path() / ("fibertune_model_policy_test_" + std::to_string(::getpid()));
    fs::remove_all(s.root);
    fs::create_directories(s.root);

    sim::RecordOptions r;
    r.episodes = 1;
    r.colors = {"yellow"};
    r.seed = kRecordSeed;
    r.out = s.dataset = s.root / "demo";
    r.env = env_options();
    r.steps_after_success = 2;
    r.video.preset = "12";
    sim::record_demonstrations(r);

    // The processor as the trainer builds it from this dataset (train/trainer.cpp): slots
    // named by their dataset keys, the dataset's statistics, LeRobot's QUANTILES default.
    const auto ds = LeRobotDataset::open(s.dataset);
    s.stats = ds->stats();
    PolicyProcessor& p = s.processor;
    p.policy.name = "pi05-tiny";
    p.policy.init_seed = 3;
    for (const auto& key : ds->camera_keys()) p.cameras.push_back({key, key});
    p.image_size = 64;
    p.state_dim = p.action_dim = sim::kNumJoints;
    p.state_stats = s.stats.at("observation.state");
    p.action_stats = s.stats.at("action");
    p.fps = ds->info().fps;
    p.robot_type = ds->info().robot_type;

    auto policy = make_policy(p.policy);
    CheckpointWrite w;
    w.policy = policy.get();
    w.processor = &p;
    w.progress.step = 1;
    s.run = s.root / "run";
    write_checkpoint(s.run, w, 0);
  }
  static void TearDownTestSuite() {
    if (g_shared == nullptr) return;
    fs::remove_all(g_shared->root);
    delete g_shared;
    g_shared = nullptr;
  }
  void SetUp() override {
    if (!Tokenizer::available()) GTEST_SKIP() << "this build has no SentencePiece (libsentencepiece-dev)";
  }
};

// The recorded episode replayed: the observation before each frame's action, as the recorder
// saw it (same env options, colour, seed and expert).
std::vector<eval::Observation> replay(int64_t frames) {
  auto eo = env_options();
  eo.render = true;
  eo.steps_after_success = 2;
  sim::PickPlaceEnv env(eo);
  sim::ExpertOptions xo;
  xo.control_hz = env.control_hz();
  sim::ScriptedExpert expert(xo);
  const uint64_t seed = sim::demonstration_seed(kRecordSeed, "yellow", 0);
  env.set_condition("yellow");
  expert.reset(seed);
  std::vector<eval::Observation> out{env.reset(seed)};
  while (static_cast<int64_t>(out.size()) < frames) {
    const auto a = expert.plan(out.back(), 1)[0];
    auto step = env.step(a);
    if (step.done) break;
    out.push_back(std::move(step.observation));
  }
  return out;
}

double mean_abs(const torch::Tensor& a, const torch::Tensor& b) { return (a - b).abs().mean().item<double>(); }

TEST_F(ModelPolicyTest, BatchMatchesTheTrainingLoader) {
  const auto& s = *g_shared;
  ModelPolicy model(s.run);
  const auto& p = model.processor();
  EXPECT_EQ(p.cameras.size(), 2u);

  LoaderOptions lo;
  lo.batch_size = 1;
  lo.num_workers = 0;
  lo.shuffle = false;
  lo.drop_last = false;
  lo.epochs = 1;
  lo.cameras = p.cameras;
  lo.image_size = p.image_size;
  lo.action_horizon = model.horizon();
  lo.max_state_dim = model.policy().max_state_dim();
  lo.max_action_dim = model.policy().max_action_dim();
  lo.state_norm = p.state_norm;
  lo.action_norm = p.action_norm;
  lo.stats = s.stats;
  Loader loader(std::shared_ptr<const FrameSource>(LeRobotDataset::open(s.dataset)), lo);

  const std::vector<int64_t> frames = {0, 25, 60};
  const auto observations = replay(frames.back() + 1);
  ASSERT_GT(static_cast<int64_t>(observations.size()), frames.back());
  std::vector<Batch> trained, evaluated;
  for (int64_t t = 0; t <= frames.back(); ++t) {
    auto b = loader.next();
    ASSERT_TRUE(b.has_value());
    if (std::find(frames.begin(), frames.end(), t) == frames.end()) continue;
    ASSERT_EQ(b->frame_indices.item<int64_t>(), t);
    trained.push_back(std::move(*b));
    evaluated.push_back(model.make_batch(observations[static_cast<size_t>(t)]));
  }

  for (size_t i = 0; i < frames.size(); ++i) {
    const Batch& a = trained[i];
    const Batch& e = evaluated[i];
    SCOPED_TRACE("frame " + std::to_string(frames[i]));
    EXPECT_EQ(e.camera_names, a.camera_names);
    EXPECT_EQ(e.tasks, a.tasks);
    EXPECT_EQ(e.state_dim, a.state_dim);
    EXPECT_EQ(e.action_dim, a.action_dim);
    ASSERT_EQ(e.state.sizes(), a.state.sizes());
    EXPECT_TRUE(torch::equal(e.state, a.state)) << e.state << "\nvs\n" << a.state;
    EXPECT_TRUE(torch::equal(e.image_masks, a.image_masks));
    ASSERT_EQ(e.images.sizes(), a.images.sizes());
    EXPECT_EQ(e.images.sizes(), (std::vector<int64_t>{1, 2, 3, 64, 64}));
    // The video round trip (yuv420p, CRF 30) is the only difference: small on average, and far
    // below the difference between the two cameras of one frame.
    for (int64_t c = 0; c < 2; ++c) {
      const double err = mean_abs(e.images[0][c], a.images[0][c]);
      EXPECT_LT(err, 0.03) << "camera " << c;
      EXPECT_LT(err * 5, mean_abs(e.images[0][c], a.images[0][1 - c])) << "camera " << c;
    }
    // Bit-exact with the loader's kernel on the raw render: the slot holds the right camera.
    const auto& front = observations[static_cast<size_t>(frames[i])].images.at("front");
    const auto raw =
        torch::from_blob(const_cast<uint8_t*>(front.rgb.data()), {front.height, front.width, 3}, torch::kByte);
    EXPECT_TRUE(torch::equal(e.images[0][0], pi05_image_preprocess(raw, 64)));
  }
  // Frames differ more from each other than from their own decoded copy.
  EXPECT_LT(mean_abs(evaluated[0].images[0][1], trained[0].images[0][1]),
            mean_abs(evaluated[2].images[0][1], trained[0].images[0][1]));
}

TEST_F(ModelPolicyTest, EmptyAndMissingCamerasAndErrors) {
  const auto& s = *g_shared;
  PolicyProcessor p = s.processor;
  p.cameras.push_back({"empty_camera_2", ""});
  const BatchShape shape{32, 32, 50};
  auto obs = replay(1).front();

  const Batch full = observation_batch(obs, p, shape);
  EXPECT_EQ(full.camera_names,
            (std::vector<std::string>{"observation.images.front", "observation.images.wrist", "empty_camera_2"}));
  EXPECT_TRUE(torch::equal(full.image_masks, torch::tensor({{true, true, false}})));
  EXPECT_TRUE(torch::equal(full.images[0][2], torch::full({3, 64, 64}, -1.0f)));
  EXPECT_EQ(full.actions.sizes(), (std::vector<int64_t>{1, 50, 32}));
  EXPECT_EQ(full.frame_indices.item<int64_t>(), 0);
  // Zero padding past the real state width.
  EXPECT_TRUE(torch::equal(full.state[0].slice(0, 6), torch::zeros({26})));

  auto no_wrist = obs;
  no_wrist.images.erase("wrist");
  const Batch partial = observation_batch(no_wrist, p, shape);
  EXPECT_TRUE(torch::equal(partial.image_masks, torch::tensor({{true, false, false}})));
  EXPECT_TRUE(torch::equal(partial.images[0][1], torch::full({3, 64, 64}, -1.0f)));
  EXPECT_TRUE(torch::equal(partial.images[0][0], full.images[0][0]));

  const auto message = [&](const eval::Observation& o) {
    try {
      observation_batch(o, p, shape);
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  auto blind = obs;
  blind.images.clear();
  const auto none = message(blind);
  EXPECT_NE(none.find("no observation image matches"), std::string::npos) << none;
  EXPECT_NE(none.find("observation.images.front"), std::string::npos) << none;
  EXPECT_EQ(none.find('\n'), std::string::npos);

  auto wide = obs;
  wide.state.push_back(0);
  const auto width = message(wide);
  EXPECT_NE(width.find("7 values"), std::string::npos) << width;
  EXPECT_NE(width.find("has 6"), std::string::npos) << width;

  auto torn = obs;
  torn.images.at("front").rgb.resize(10);
  EXPECT_NE(message(torn).find("observation image 'front'"), std::string::npos) << message(torn);

  EXPECT_EQ(observation_camera_name("observation.images.front"), "front");
  EXPECT_EQ(observation_camera_name("top"), "top");
  EXPECT_EQ(observation_camera_name(""), "");
}

TEST_F(ModelPolicyTest, ActionsAreUnnormalisedAndSeededPerEpisodeAndCall) {
  const auto& s = *g_shared;
  ModelPolicy model(s.run / "checkpoints" / "000001" / "pretrained_model");
  EXPECT_EQ(model.name(), fs::canonical(s.run / "checkpoints" / "000001").string());
  const auto obs = replay(1).front();

  model.reset(5);
  const auto first = model.sample_actions(obs);
  const auto second = model.sample_actions(obs);  // call 1 of the same episode
  EXPECT_EQ(first.sizes(), (std::vector<int64_t>{model.horizon(), 6}));
  EXPECT_EQ(first.scalar_type(), torch::kFloat);
  EXPECT_TRUE(torch::isfinite(first).all().item<bool>());
  EXPECT_FALSE(torch::equal(first, second));

  model.reset(5);
  EXPECT_TRUE(torch::equal(model.sample_actions(obs), first));
  model.reset(6);
  EXPECT_FALSE(torch::equal(model.sample_actions(obs), first));

  // The reference: the policy's normalised chunk on the same generator, truncated to the real
  // action width and mapped back with the dataset's quantiles.
  auto generator = at::make_generator<at::CPUGeneratorImpl>(sample_seed(5, 0));
  const auto raw = model.policy().sample_actions(model.make_batch(obs), generator);
  ASSERT_EQ(raw.sizes(), (std::vector<int64_t>{1, model.horizon(), 32}));
  const auto& p = model.processor();
  const auto expected = (raw[0].slice(1, 0, 6) + 1) * (p.action_stats.q99 - p.action_stats.q01).to(torch::kFloat) / 2 +
                        p.action_stats.q01.to(torch::kFloat);
  EXPECT_TRUE(torch::allclose(first, expected, 1e-5, 1e-4)) << (first - expected).abs().max();
}

TEST_F(ModelPolicyTest, OffsetActionsAreAddedToTheObservedState) {
  // The same weights and statistics, trained as joint offsets (data.delta_action_dims): the
  // returned targets are the absolute policy's output plus the observed state in those joints.
  const auto& s = *g_shared;
  PolicyProcessor p = s.processor;
  p.delta_action_dims = {0, 1, 2, 3, 4};
  auto policy = make_policy(p.policy);
  CheckpointWrite w;
  w.policy = policy.get();
  w.processor = &p;
  w.progress.step = 1;
  const auto run = s.root / "run_delta";
  write_checkpoint(run, w, 0);

  const auto obs = replay(1).front();
  ModelPolicy absolute(s.run), offsets(run);
  absolute.reset(5);
  offsets.reset(5);
  const auto a = absolute.sample_actions(obs), d = offsets.sample_actions(obs);
  auto state = torch::tensor(obs.state).clone();
  state[5] = 0;  // the gripper stays absolute
  EXPECT_TRUE(torch::allclose(d, a + state, 1e-5, 1e-4)) << (d - a - state).abs().max();
}

TEST_F(ModelPolicyTest, LoadErrorsAreOneLine) {
  const auto message = [](const fs::path& path, const std::string& device = "cpu", const std::string& dtype = "") {
    ModelPolicyOptions o;
    o.device = device;
    o.dtype = dtype;
    try {
      ModelPolicy m(path, o);
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  const auto missing = message(g_shared->root / "nowhere");
  EXPECT_NE(missing.find("no such checkpoint"), std::string::npos) << missing;
  const auto device = message(g_shared->run, "tpu");
  EXPECT_NE(device.find("expected cpu, cuda or cuda:N, got 'tpu'"), std::string::npos) << device;
  const auto dtype = message(g_shared->run, "cpu", "float16");
  EXPECT_NE(dtype.find("unknown dtype 'float16'"), std::string::npos) << dtype;
}

struct CliResult {
  int exit_code;
  std::string out, err;
};

CliResult run_cli(const std::string& args) {
  const auto out = g_shared->root / "stdout", err = g_shared->root / "stderr";
  const std::string cmd =
      std::string(FIBERTUNE_CLI_PATH) + " --threads 1 " + args + " >" + out.string() + " 2>" + err.string();
  const int status = std::system(cmd.c_str());
  return {WIFEXITED(status) ? WEXITSTATUS(status) : -1, testing::read_bytes(out), testing::read_bytes(err)};
}

TEST_F(ModelPolicyTest, CommandLineEvaluatesACheckpoint) {
  const auto out = g_shared->root / "eval";
  const auto r = run_cli("eval --checkpoint " + g_shared->run.string() +
                         " --colors yellow,green --trials-per-color 1 --replan-steps 25 --videos 0 --size " +
                         std::to_string(kImageSide) + " --out " + out.string());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  std::ifstream in(out / "eval.json");
  const auto j = nlohmann::json::parse(in);
  EXPECT_EQ(j["all"]["trials"], 2);
  EXPECT_EQ(j["held_out_pooled"]["trials"], 1);
  const auto step_dir = fs::canonical(g_shared->run / "checkpoints" / "000001").string();
  EXPECT_EQ(j["policy"], step_dir);
  EXPECT_EQ(j["provenance"]["config"]["checkpoint"], step_dir);
  EXPECT_EQ(j["provenance"]["config"]["policy"], "checkpoint");
  EXPECT_EQ(j["provenance"]["config"]["horizon"], 50);
  // Every trial ran to its end under the policy, one query per 25 steps started.
  int64_t queries = 0;
  for (const auto& t : j["trials"]) queries += (t["steps"].get<int64_t>() + 24) / 25;
  EXPECT_GT(queries, 0);
  EXPECT_EQ(j["timing"]["policy"]["queries"].get<int64_t>(), queries);
  EXPECT_GT(j["timing"]["episodes_per_second"].get<double>(), 0);
  EXPECT_NE(r.out.find("episodes/s"), std::string::npos) << r.out;
}

TEST_F(ModelPolicyTest, CommandLineRefusesBadInvocations) {
  const auto bad = run_cli("eval --checkpoint " + (g_shared->root / "nowhere").string() + " --trials-per-color 1");
  EXPECT_NE(bad.exit_code, 0);
  EXPECT_NE(bad.err.find("no such checkpoint"), std::string::npos) << bad.err;
  EXPECT_EQ(std::count(bad.err.begin(), bad.err.end(), '\n'), 1) << bad.err;

  const auto both = run_cli("eval --checkpoint " + g_shared->run.string() + " --policy expert --trials-per-color 1");
  EXPECT_NE(both.exit_code, 0);
  EXPECT_NE(both.err.find("mutually exclusive"), std::string::npos) << both.err;
  EXPECT_EQ(std::count(both.err.begin(), both.err.end(), '\n'), 1) << both.err;
}

TEST_F(ModelPolicyTest, FeaturesOfACheckpointOnDatasetFrames) {
  // The hooked tokens, paired teacher tokens, first normalised actions and colour labels of
  // evenly spaced frames; the same frames give the same features.
  const auto& s = *g_shared;
  FeatureOptions o;
  o.max_frames = 8;
  o.colors = {"orange", "yellow"};
  const auto f = extract_features(s.run, s.dataset, o);
  const int64_t n = f.tokens.size(0);
  ASSERT_GE(n, 4);
  ASSERT_LE(n, 8);
  EXPECT_EQ(f.tokens.dim(), 3);
  EXPECT_EQ(f.tokens.size(1), 16);  // pi05-tiny: a 4 x 4 grid a camera
  EXPECT_EQ(f.teacher.sizes().slice(0, 2), f.tokens.sizes().slice(0, 2));
  EXPECT_EQ(f.actions.sizes(), (std::vector<int64_t>{n, 6}));
  EXPECT_TRUE(torch::equal(f.colors, torch::ones({n}, torch::kLong)));  // "yellow", the second word
  EXPECT_TRUE(f.frames.diff().gt(1).all().item<bool>());                // spread, in order
  const auto again = extract_features(s.run, s.dataset, o);
  EXPECT_TRUE(torch::equal(f.tokens, again.tokens));
  EXPECT_TRUE(torch::equal(f.teacher, again.teacher));
  // Another instruction changes the hooked tokens (the prefix attends both ways) but not the
  // labels, which come from the frames' tasks, nor the teacher's tokens of the same images.
  o.prompt = "pick up the block and place it in the box";
  const auto neutral = extract_features(s.run, s.dataset, o);
  EXPECT_TRUE(torch::equal(neutral.colors, f.colors));
  EXPECT_TRUE(torch::equal(neutral.teacher, f.teacher));
  EXPECT_FALSE(torch::equal(neutral.tokens, f.tokens));
  o.prompt.clear();
  o.hook.camera = 5;
  EXPECT_THROW(extract_features(s.run, s.dataset, o), Error);
}

TEST_F(ModelPolicyTest, CommandLineDiagnosesACheckpoint) {
  const auto dump = g_shared->root / "features.safetensors";
  const auto r = run_cli("diagnose --checkpoint " + g_shared->run.string() + " --dataset " +
                         g_shared->dataset.string() + " --max-frames 12 --folds 2 --json --dump " + dump.string());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_TRUE(j.contains("color_decodability")) << r.out;
  EXPECT_EQ(j["color_decodability"]["frames_per_color"]["yellow"], j["samples"]);
  // --json-out writes the same object to a file.
  const auto file = g_shared->root / "diagnostics.json";
  const auto saved = run_cli("diagnose --checkpoint " + g_shared->run.string() + " --dataset " +
                             g_shared->dataset.string() + " --max-frames 12 --folds 2 --json-out " + file.string());
  ASSERT_EQ(saved.exit_code, 0) << saved.err;
  EXPECT_EQ(nlohmann::json::parse(testing::read_bytes(file)), j);
  // The dump is a valid --features input and gives the same diagnostics.
  const auto again = run_cli("diagnose --features " + dump.string() + " --folds 2 --json");
  ASSERT_EQ(again.exit_code, 0) << again.err;
  const auto k = nlohmann::json::parse(again.out);
  EXPECT_EQ(k["residual_cka"], j["residual_cka"]);
  EXPECT_EQ(k["probe_r2"], j["probe_r2"]);
  const auto lone = run_cli("diagnose --checkpoint " + g_shared->run.string());
  EXPECT_NE(lone.exit_code, 0);
  EXPECT_NE(lone.err.find("--dataset"), std::string::npos) << lone.err;
  const auto both = run_cli("diagnose --checkpoint " + g_shared->run.string() + " --features " + dump.string());
  EXPECT_NE(both.err.find("not both"), std::string::npos) << both.err;
}

}  // namespace
}  // namespace fibertune::eval
