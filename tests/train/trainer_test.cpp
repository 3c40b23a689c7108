// The training loop end to end on the tiny pi0.5 and the random tiny RADIO teacher, on a small
// synthetic LeRobot v3.0 dataset: run files, exact resumption, the controlled comparison's
// shared step 0, refusals, the command line, presets and the shipped example configs.
#include <ATen/record_function.h>
#include <gtest/gtest.h>
#include <torch/torch.h>
#include <unistd.h>

#include <atomic>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/error.h"
#include "data/episode.h"
#include "data/lerobot/dataset.h"
#include "data/lerobot/info.h"
#include "data/lerobot/writer.h"
#include "models/tokenizer.h"
#include "nn/tensor_file.h"
#include "support/jsonl.h"
#include "support/test_support.h"
#include "train/checkpoint.h"
#include "train/distributed.h"
#include "train/train_config.h"
#include "train/trainer.h"

namespace fibertune {
namespace {

using testing::error_of;
using testing::read_bytes;
using testing::read_jsonl;

namespace fs = std::filesystem;

const std::string kFront = "observation.images.front";
const std::string kWrist = "observation.images.wrist";

// [T, 64, 64, 3] uint8: a gradient with a square that moves with the frame and the episode.
torch::Tensor pictures(int64_t episode, int64_t length, int64_t shift) {
  std::vector<torch::Tensor> frames;
  for (int64_t i = 0; i < length; ++i) {
    auto img = torch::full({64, 64, 3}, 40 + 20 * episode + shift, torch::kByte);
    img.select(2, 0) += torch::arange(64, torch::kByte).view({1, 64}).expand({64, 64}) * 2;
    const int64_t x = (3 * i + 7 * episode + shift) % 48, y = (2 * i + shift) % 48;
    img.slice(0, y, y + 16).slice(1, x, x + 16).fill_(230);
    frames.push_back(img);
  }
  return torch::stack(frames);
}

// Three episodes of 16 frames: state [6], action [6] (smooth functions of time, so the policy
// has something to fit), a front and a wrist camera at 64 x 64.
void write_dataset(const fs::path& dir) {
  std::vector<FeatureSpec> features = {
      {"observation.state", FeatureType::kFloat32, {6}, {}, nullptr},
      {"action", FeatureType::kFloat32, {6}, {}, nullptr},
      {kFront, FeatureType::kVideo, {64, 64, 3}, {}, nullptr},
      {kWrist, FeatureType::kVideo, {64, 64, 3}, {}, nullptr},
  };
  LeRobotWriterOptions options;
  options.fps = 10;
  options.robot_type = "so101";
  LeRobotWriter writer(dir, features, options);
  for (int64_t e = 0; e < 3; ++e) {
    const int64_t n = 16;
    Episode ep;
    ep.task = e % 2 == 0 ? "pick up the red block" : "pick up the blue block";
    auto t = torch::arange(n, torch::kFloat).view({n, 1}) / n;
    auto j = torch::arange(6, torch::kFloat).view({1, 6});
    ep.features["observation.state"] = torch::sin(t * 3 + j + e).contiguous();
    ep.features["action"] = torch::cos(t * 2 + j * 0.5 - e).contiguous();
    ep.cameras[kFront] = pictures(e, n, 0);
    ep.cameras[kWrist] = pictures(e, n, 11);
    writer.add_episode(ep);
  }
  writer.finish();
}

class TrainerTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    root_ = fs::temp_directory_path() / ("fibertune_trainer_test_" + std::to_string(::getpid()));
    fs::remove_all(root_);
    fs::create_directories(root_);
    if (!Tokenizer::available()) return;
    write_dataset(root_ / "dataset");
  }
  static void TearDownTestSuite() { fs::remove_all(root_); }

  void SetUp() override {
    if (!Tokenizer::available()) GTEST_SKIP() << "built without SentencePiece (Debian: libsentencepiece-dev)";
#ifndef FIBERTUNE_TEST_HAVE_VIDEO
    GTEST_SKIP() << "fibertune_video was built without FFmpeg";
#endif
  }

  // pi05-tiny from a random init with the random radio-tiny teacher: batch 2 x accumulation 2,
  // no loader threads, a log line and every second step a checkpoint.
  static TrainOptions tiny(const std::string& run) {
    TrainOptions o;
    o.output_dir = root_ / run;
    o.steps = 4;
    o.grad_accum = 2;
    o.seed = 7;
    o.log_every = 1;
    o.save_every = 2;
    o.keep_last = 0;
    o.data.dataset = root_ / "dataset";
    o.data.loader.batch_size = 2;
    o.data.loader.num_workers = 0;
    o.data.loader.seed = 5;
    o.policy.name = "pi05-tiny";
    o.policy.init_seed = 3;
    o.teacher.name = "radio-tiny";
    o.objective.variant = Variant::kFiberTune;
    o.objective.adapter_hidden = 64;
    o.objective.schedule.warmup_steps = 0;  // the terms act from step 0
    o.objective.schedule.lambda_align = 0.1;
    o.objective.schedule.lambda_rank = 0.05;
    o.optim.lr = 1e-3;
    o.schedule.peak_lr = 1e-3;
    o.schedule.decay_lr = 1e-4;
    o.schedule.warmup_steps = 1;
    o.schedule.decay_steps = 4;
    // The schedule must not depend on train.steps, since the resume test stops a run early by
    // asking for fewer steps (an interrupted run keeps its steps and needs no such care).
    o.schedule.scale_to_steps = false;
    return o;
  }

  // Run A of the resume test (4 steps straight), trained once for the tests that read it.
  static const TrainResult& run_a() {
    static const TrainResult result = train(tiny("a"));
    return result;
  }

  static fs::path root_;
};

fs::path TrainerTest::root_;

TEST_F(TrainerTest, WritesMetricsCheckpointsAndRunFiles) {
  const auto& a = run_a();
  const fs::path dir = root_ / "a";
  EXPECT_EQ(a.steps_done, 4);
  EXPECT_EQ(a.resumed_from, 0);
  ASSERT_EQ(a.logged.size(), 4u);
  const auto lines = read_jsonl(dir / "metrics.jsonl");
  ASSERT_EQ(lines.size(), 4u);
  for (int64_t s = 0; s < 4; ++s) {
    const auto& m = lines[s];
    EXPECT_EQ(m["step"].get<int64_t>(), s);
    for (const char* key :
         {"lr", "task_loss", "aux_weighted", "align", "rank", "lambda_align", "lambda_rank", "rho_aux", "h_shape",
          "removed_energy", "probe_mse", "align_cosine", "grad_norm", "samples_per_s"}) {
      ASSERT_TRUE(m[key].is_number()) << key << " at step " << s << ": " << m.dump();
      EXPECT_TRUE(std::isfinite(m[key].get<double>())) << key;
    }
    EXPECT_GT(m["task_loss"].get<double>(), 0);
    EXPECT_GT(m["rho_aux"].get<double>(), 0);
    EXPECT_DOUBLE_EQ(m["lambda_align"].get<double>(), 0.1);
    EXPECT_DOUBLE_EQ(m["task_loss"].get<double>(), a.logged[s].task_loss);
    // The filter removes a share of the energy; the cosine reached is minus the loss.
    EXPECT_GE(m["removed_energy"].get<double>(), 0);
    EXPECT_LE(m["removed_energy"].get<double>(), 1);
    EXPECT_GE(m["probe_mse"].get<double>(), 0);
    EXPECT_DOUBLE_EQ(m["align_cosine"].get<double>(), -m["align"].get<double>());
    ASSERT_TRUE(m["batch_hash"].is_string());
    EXPECT_EQ(m["batch_hash"].get<std::string>().size(), 16u);
    if (s > 0) {
      EXPECT_NE(m["batch_hash"], lines[s - 1]["batch_hash"]) << "step " << s;
      EXPECT_NE(m["batch_chain"], lines[s - 1]["batch_chain"]) << "step " << s;
    }
  }
  // The LR schedule: warm-up from peak / 2 at step 0, then the cosine to the floor at step 4.
  EXPECT_DOUBLE_EQ(lines[0]["lr"].get<double>(), 0.5e-3);
  EXPECT_DOUBLE_EQ(lines[1]["lr"].get<double>(), 1e-3 * (0.1 + 0.9 * 0.5 * (1 + std::cos(M_PI / 4))));

  for (const char* step : {"000002", "000004"}) {
    EXPECT_TRUE(fs::exists(dir / "checkpoints" / step / "pretrained_model" / "model.safetensors")) << step;
    EXPECT_TRUE(fs::exists(dir / "checkpoints" / step / "training_state" / "optimizer_state.safetensors")) << step;
    EXPECT_TRUE(fs::exists(dir / "checkpoints" / step / "training_state" / "objective_state.safetensors")) << step;
  }
  EXPECT_EQ(fs::canonical(dir / "checkpoints" / "last"), fs::canonical(dir / "checkpoints" / "000004"));
  EXPECT_EQ(fs::canonical(a.last_checkpoint), fs::canonical(dir / "checkpoints" / "000004"));

  // config.toml is the resolved run: read back through the same bindings it gives the options.
  TrainOptions back;
  Config config;
  bind_train_options(config, back);
  config.load_file(dir / "config.toml");
  EXPECT_EQ(back.steps, 4);
  EXPECT_EQ(back.grad_accum, 2);
  EXPECT_EQ(back.data.loader.batch_size, 2);
  EXPECT_EQ(back.objective.variant, Variant::kFiberTune);
  EXPECT_DOUBLE_EQ(back.objective.schedule.lambda_rank, 0.05);
  EXPECT_EQ(back.data.dataset, root_ / "dataset");

  const auto run = nlohmann::json::parse(read_bytes(dir / "run.json"));
  EXPECT_EQ(run["seed"].get<uint64_t>(), 7u);
  EXPECT_TRUE(run["git_revision"].is_string());
  EXPECT_NE(run["runtime"].get<std::string>().find("LibTorch"), std::string::npos);
  ASSERT_EQ(run["invocations"].size(), 1u);
  EXPECT_TRUE(run["invocations"][0]["start_time"].is_string());
}

TEST_F(TrainerTest, ResumeReproducesTheUninterruptedRunBitForBit) {
  run_a();
  auto b = tiny("b");
  b.steps = 2;
  const auto first = train(b);
  EXPECT_EQ(first.steps_done, 2);
  b.steps = 4;
  const auto second = train(b);
  EXPECT_EQ(second.resumed_from, 2);
  EXPECT_EQ(second.steps_done, 4);
  ASSERT_EQ(second.logged.size(), 2u);
  EXPECT_EQ(second.logged[0].step, 2);
  EXPECT_EQ(second.logged[0].task_loss, run_a().logged[2].task_loss);
  EXPECT_EQ(second.logged[1].task_loss, run_a().logged[3].task_loss);
  EXPECT_EQ(second.logged[1].grad_norm, run_a().logged[3].grad_norm);

  const fs::path ca = root_ / "a" / "checkpoints" / "000004", cb = root_ / "b" / "checkpoints" / "000004";
  for (const char* file : {"pretrained_model/model.safetensors", "training_state/optimizer_state.safetensors",
                           "training_state/objective_state.safetensors"}) {
    const auto x = read_bytes(ca / file), y = read_bytes(cb / file);
    EXPECT_FALSE(x.empty()) << file;
    EXPECT_TRUE(x == y) << file << " differs between the straight and the resumed run";
  }
  // The resumed run's metrics continue the first invocation's lines, one per step.
  const auto lines = read_jsonl(root_ / "b" / "metrics.jsonl");
  ASSERT_EQ(lines.size(), 4u);
  const auto straight = read_jsonl(root_ / "a" / "metrics.jsonl");
  for (int64_t s = 0; s < 4; ++s) {
    EXPECT_EQ(lines[s]["step"].get<int64_t>(), s);
    EXPECT_EQ(lines[s]["batch_hash"], straight[s]["batch_hash"]) << "step " << s;
    EXPECT_EQ(lines[s]["batch_chain"], straight[s]["batch_chain"]) << "step " << s;
  }
  const auto run = nlohmann::json::parse(read_bytes(root_ / "b" / "run.json"));
  ASSERT_EQ(run["invocations"].size(), 2u);
  EXPECT_EQ(run["invocations"][1]["resumed_from"].get<int64_t>(), 2);
}

TEST_F(TrainerTest, BaselineSharesStepZeroAndLogsNoAuxTerms) {
  auto o = tiny("baseline");
  o.objective.variant = Variant::kBaseline;
  o.steps = 1;
  const auto base = train(o);
  const auto run = nlohmann::json::parse(read_bytes(root_ / "baseline" / "run.json"));
  EXPECT_EQ(run["variant"].get<std::string>(), "baseline");
  EXPECT_TRUE(run["validation_episodes"].empty());
  ASSERT_EQ(base.logged.size(), 1u);
  // Same init, data and flow draws: the task loss of step 0 is the same number.
  EXPECT_EQ(base.logged[0].task_loss, run_a().logged[0].task_loss);
  EXPECT_EQ(base.logged[0].aux_weighted, 0);
  EXPECT_EQ(base.logged[0].lambda_align, 0);
  EXPECT_TRUE(std::isnan(base.logged[0].rho_aux));
  const auto lines = read_jsonl(root_ / "baseline" / "metrics.jsonl");
  ASSERT_EQ(lines.size(), 1u);
  for (const char* key : {"align", "rank", "rho_aux", "h_shape", "removed_energy", "probe_mse", "align_cosine"})
    EXPECT_TRUE(lines[0][key].is_null()) << key;
  // The arms of one seed see the same batches: the controlled protocol, checked by hash.
  EXPECT_EQ(lines[0]["batch_hash"], read_jsonl(root_ / "a" / "metrics.jsonl")[0]["batch_hash"]);
  EXPECT_EQ(lines[0]["batch_chain"], read_jsonl(root_ / "a" / "metrics.jsonl")[0]["batch_chain"]);
  EXPECT_FALSE(
      fs::exists(root_ / "baseline" / "checkpoints" / "000001" / "training_state" / "objective_state.safetensors"));
  // The fibertune run's weights moved differently from the baseline's after the same step 0.
  EXPECT_NE(base.logged[0].grad_norm, run_a().logged[0].grad_norm);
}

TEST_F(TrainerTest, RefusesToOverwriteAndNamesBadSettings) {
  run_a();
  auto o = tiny("a");
  o.resume = false;
  const auto e = error_of([&] { train(o); });
  EXPECT_NE(e.find("train.resume=false"), std::string::npos) << e;
  EXPECT_NE(e.find("000004"), std::string::npos) << e;

  // A dangling `last` (its step folder deleted) is refused; the run's files stay as they were.
  const fs::path run = root_ / "a";
  const std::string config_before = read_bytes(run / "config.toml");
  const std::string metrics_before = read_bytes(run / "metrics.jsonl");
  fs::rename(run / "checkpoints" / "000004", root_ / "moved");
  o.resume = true;
  const auto dangling = error_of([&] { train(o); });
  EXPECT_NE(dangling.find("checkpoints/last: points to"), std::string::npos) << dangling;
  EXPECT_NE(dangling.find("which does not exist"), std::string::npos) << dangling;
  EXPECT_EQ(read_bytes(run / "config.toml"), config_before);
  EXPECT_EQ(read_bytes(run / "metrics.jsonl"), metrics_before);
  fs::rename(root_ / "moved", run / "checkpoints" / "000004");  // later tests compare against run a

  TrainOptions options;
  const auto bad = error_of([&] { resolve_train_options({{ConfigSource::Kind::kOverride, "optim.lrr=1"}}, options); });
  EXPECT_NE(bad.find("optim.lrr"), std::string::npos) << bad;
  const fs::path file = root_ / "bad.toml";
  std::ofstream(file) << "[objective]\nvariant = \"fibretune\"\n";
  const auto bad_variant = error_of([&] {
    resolve_train_options({{ConfigSource::Kind::kFile, file.string()}}, options);
  });
  EXPECT_NE(bad_variant.find("objective.variant"), std::string::npos) << bad_variant;
  EXPECT_NE(bad_variant.find("bad.toml"), std::string::npos) << bad_variant;

  auto missing = tiny("missing");
  missing.data.dataset = root_ / "no_dataset";
  EXPECT_NE(error_of([&] { train(missing); }).find("no_dataset"), std::string::npos);
  auto camera = tiny("camera");
  camera.data.camera_keys = {"observation.images.top"};
  EXPECT_NE(error_of([&] { train(camera); }).find("observation.images.top"), std::string::npos);
}

TEST_F(TrainerTest, HoldsOutValidationEpisodesAndStopsAtTheEpochLimit) {
  auto o = tiny("split");
  o.objective.variant = Variant::kBaseline;
  o.data.val_fraction = 0.34;  // one of the three episodes
  o.data.loader.epochs = 1;    // 32 frames / batch 2 = 16 batches = 8 steps of 2 micro-batches
  o.steps = 100;
  o.log_every = 100;
  const auto result = train(o);
  EXPECT_EQ(result.steps_done, 8);
  const auto run = nlohmann::json::parse(read_bytes(root_ / "split" / "run.json"));
  ASSERT_EQ(run["validation_episodes"].size(), 1u);
  ASSERT_EQ(run["train_episodes"].size(), 2u);
  EXPECT_NE(run["validation_episodes"][0], run["train_episodes"][0]);
  EXPECT_NE(run["validation_episodes"][0], run["train_episodes"][1]);
  EXPECT_TRUE(fs::exists(root_ / "split" / "checkpoints" / "000008"));
}

TEST_F(TrainerTest, ValidationLossAndJointOffsets) {
  // train.val_every logs the task loss on fixed held-out batches: at step 0, every val_every
  // steps and the last, identically for a rerun; data.delta_action_dims trains offsets and the
  // checkpoint's processor carries the dimensions and the offsets' statistics.
  auto o = tiny("val");
  o.objective.variant = Variant::kBaseline;
  o.data.val_fraction = 0.34;
  o.val_every = 2;
  o.val_batches = 2;
  o.steps = 5;
  o.data.loader.delta_action_dims = {0, 1, 2, 3, 4};
  const auto first = train(o);
  ASSERT_EQ(first.logged.size(), 5u);
  for (const auto& m : first.logged) {
    const bool due = m.step % 2 == 0 || m.step == 4;
    EXPECT_EQ(std::isfinite(m.val_task_loss), due) << "step " << m.step;
  }
  o.output_dir = root_ / "val_again";
  const auto second = train(o);
  for (size_t i = 0; i < first.logged.size(); ++i)
    if (std::isfinite(first.logged[i].val_task_loss)) {
      EXPECT_EQ(first.logged[i].val_task_loss, second.logged[i].val_task_loss) << "step " << i;
    }
  const auto read = read_checkpoint(first.last_checkpoint, /*training_state=*/false);
  EXPECT_EQ(read.processor.delta_action_dims, (std::vector<int64_t>{0, 1, 2, 3, 4}));
  // The offsets' statistics, not the dataset's absolute ones (state and action differ here).
  const auto absolute = LeRobotDataset::open(root_ / "dataset")->stats().at("action");
  EXPECT_FALSE(torch::allclose(read.processor.action_stats.q99, absolute.q99));

  auto bad = tiny("val_bad");
  bad.val_every = 2;
  EXPECT_NE(error_of([&] { train(bad); }).find("data.val_fraction"), std::string::npos);
}

TEST_F(TrainerTest, DiagnosticsOnTheValidationFramesForEveryVariant) {
  // train.diagnose_every: the paper's diagnostics of the held-out frames at step 0, every
  // diagnose_every steps and the last, for Baseline too (the teacher is loaded to measure).
  auto o = tiny("diag");
  o.objective.variant = Variant::kBaseline;
  o.data.val_fraction = 0.34;
  o.diagnose_every = 2;
  o.val_batches = 3;
  o.steps = 4;
  const auto run = train(o);
  ASSERT_EQ(run.logged.size(), 4u);
  for (const auto& m : run.logged) {
    const bool due = m.step % 2 == 0 || m.step == 3;
    EXPECT_EQ(std::isfinite(m.diag_residual_cka), due) << "step " << m.step;
    if (!due) continue;
    EXPECT_GE(m.diag_residual_cka, 0);
    EXPECT_LE(m.diag_residual_cka, 1 + 1e-9);
    EXPECT_GE(m.diag_residual_effective_rank, 1 - 1e-9);
    EXPECT_TRUE(std::isfinite(m.diag_probe_r2));
    EXPECT_GT(m.diag_h_shape, 0);
    EXPECT_TRUE(std::isnan(m.val_task_loss));  // val_every stays off
  }
  const auto lines = read_jsonl(root_ / "diag" / "metrics.jsonl");
  EXPECT_TRUE(lines[0]["diag_residual_cka"].is_number());
  EXPECT_TRUE(lines[1]["diag_residual_cka"].is_null());
  // The weights moved between the measurements, and so did the tokens they describe.
  EXPECT_NE(run.logged[0].diag_residual_effective_rank, run.logged[3].diag_residual_effective_rank);

  auto bad = tiny("diag_bad");
  bad.diagnose_every = 2;
  EXPECT_NE(error_of([&] { train(bad); }).find("train.diagnose_every needs held-out episodes"), std::string::npos);
}

TEST_F(TrainerTest, NonFiniteLossNamesTheStep) {
  auto o = tiny("nan");
  o.steps = 3;
  o.save_every = 1;
  o.optim.lr = 1e30;  // the first update blows the weights up
  o.optim.weight_decay = 0;
  const auto e = error_of([&] { train(o); });
  EXPECT_NE(e.find("non-finite loss at step 1"), std::string::npos) << e;
  EXPECT_NE(e.find("000001"), std::string::npos) << e;
  EXPECT_TRUE(fs::exists(root_ / "nan" / "checkpoints" / "000001" / "pretrained_model" / "model.safetensors"));
}

// Data parallelism end to end, through the command line's launcher: 2 Gloo ranks x 1 sample
// train as 1 rank x 2 (the loader cuts the same global batches, the flow draw is keyed on the
// sample's place in the global batch, the probe's statistics and the gradients are reduced), and
// a 2-rank run resumed at step 2 reproduces the straight 2-rank run bit for bit. residual_align:
// the rank prior is a covariance over each rank's own tokens, which no reduction makes equal.
TEST_F(TrainerTest, TwoRanksTrainAsOneAndResumeExactly) {
  if (!distributed_backend_available("gloo")) GTEST_SKIP() << "this build has no c10d Gloo backend";
  auto one = tiny("dp_one");
  one.objective.variant = Variant::kResidualAlign;
  // A probe fitted to a few samples in d = 64 is ill-conditioned at the default ridge: the
  // float rounding by which batch-1 and batch-2 matrix products differ (1e-7) comes out of it
  // 1e3 times larger. A larger ridge compares the reductions, not the conditioning.
  one.objective.probe.ridge = 1.0;
  const auto single = train(one);
  const auto two_ranks = [&](const std::string& name, int64_t steps) {
    const auto out = root_ / (name + ".out");
    const std::string cmd =
        std::string(FIBERTUNE_CLI_PATH) + " --threads 1 train --nproc-per-node 2 --config " +
        (root_ / "dp_one" / "config.toml").string() + " --train.output_dir=" + (root_ / name).string() +
        " --data.batch_size=1 --train.steps=" + std::to_string(steps) + " >" + out.string() + " 2>&1";
    const int status = std::system(cmd.c_str());
    EXPECT_EQ(WEXITSTATUS(status), 0) << read_bytes(out);
  };
  two_ranks("dp_two", 4);
  const auto lines = read_jsonl(root_ / "dp_two" / "metrics.jsonl");
  ASSERT_EQ(lines.size(), 4u);
  for (size_t s = 0; s < 4; ++s) {
    EXPECT_NEAR(lines[s]["task_loss"].get<double>(), single.logged[s].task_loss, 1e-5 * single.logged[s].task_loss)
        << "step " << s;
    EXPECT_NEAR(lines[s]["align"].get<double>(), single.logged[s].align, 1e-4) << "step " << s;  // a cosine
  }
  const auto weights = [&](const std::string& run) {
    return load_tensors(root_ / run / "checkpoints" / "000004" / "pretrained_model" / "model.safetensors");
  };
  // Adam divides by the root of the squared gradient, so a weight whose gradient is ~0 can move
  // by up to lr on rounding alone: compare the mean difference, against the ~lr x 4 the weights
  // moved (the largest single difference is ~1e-3 here, the mean ~1e-6).
  const auto a = weights("dp_one"), b = weights("dp_two");
  ASSERT_EQ(a.size(), b.size());
  double diff = 0, count = 0;
  for (const auto& [name, t] : a) {
    diff += (t - b.at(name)).abs().sum().item<double>();
    count += static_cast<double>(t.numel());
  }
  EXPECT_LT(diff / count, 1e-5) << "mean weight difference, 2 x 1 against 1 x 2, after 4 steps at lr 1e-3";

  two_ranks("dp_resumed", 2);
  two_ranks("dp_resumed", 4);
  const fs::path straight = root_ / "dp_two" / "checkpoints" / "000004";
  const fs::path resumed = root_ / "dp_resumed" / "checkpoints" / "000004";
  for (const char* file : {"pretrained_model/model.safetensors", "training_state/optimizer_state.safetensors",
                           "training_state/objective_state.safetensors"}) {
    EXPECT_TRUE(read_bytes(straight / file) == read_bytes(resumed / file)) << file << " differs after a 2-rank resume";
  }
}

// Host reads of tensor scalars while `f` runs: every Tensor::item() goes through
// aten::_local_scalar_dense, and on a GPU each one waits for the device.
std::atomic<int64_t> scalar_reads{0};

std::unique_ptr<at::ObserverContext> count_scalar_read(const at::RecordFunction& fn) {
  if (std::strcmp(fn.name(), "aten::_local_scalar_dense") == 0) ++scalar_reads;
  return nullptr;
}

int64_t scalar_reads_during(const std::function<void()>& f) {
  const auto handle = at::addGlobalCallback(at::RecordFunctionCallback(&count_scalar_read));
  const int64_t before = scalar_reads.load();
  f();
  at::removeCallback(handle);
  return scalar_reads.load() - before;
}

TEST_F(TrainerTest, ASteadyStateStepReadsNothingBackPerMicroBatch) {
  ASSERT_EQ(scalar_reads_during([] { (void)torch::ones({1}).item<float>(); }), 1);  // the counter counts
  // Runs of 3 and 7 steps that log, validate and checkpoint alike (at step 0 and at the end):
  // their difference is what 4 steady-state steps of FiberTune (2 micro-batches each) read.
  const auto run = [&](const std::string& name, int64_t steps) {
    auto o = tiny(name);
    o.steps = steps;
    o.log_every = 1000;
    o.save_every = 1000;
    return scalar_reads_during([&] { train(o); });
  };
  const int64_t short_run = run("reads3", 3), long_run = run("reads7", 7);
  const double per_step = static_cast<double>(long_run - short_run) / 4.0;
  RecordProperty("scalar_reads_per_step", std::to_string(per_step));
  // The trainer's own read per step is one copy of the step's sums to the host, not a scalar read.
  EXPECT_LE(per_step, 1.0) << "3 steps: " << short_run << " reads, 7 steps: " << long_run;
}

TEST_F(TrainerTest, CommandLineWritesARunDirectory) {
  const fs::path config = root_ / "cli.toml", run = root_ / "cli_run";
  std::ofstream(config) << "[train]\noutput_dir = \"" << run.string() << "\"\nsteps = 50\ngrad_accum = 1\n"
                        << "log_every = 1\n[data]\ndataset = \"" << (root_ / "dataset").string()
                        << "\"\nbatch_size = 2\nnum_workers = 0\n[objective]\nvariant = \"baseline\"\n";
  const auto out = root_ / "cli.out";
  const std::string cmd = std::string(FIBERTUNE_CLI_PATH) + " --threads 1 train --config " + config.string() +
                          " --train.steps=2 --policy.init_seed=4 >" + out.string() + " 2>&1";
  const int status = std::system(cmd.c_str());
  ASSERT_EQ(WEXITSTATUS(status), 0) << read_bytes(out);
  EXPECT_NE(read_bytes(out).find("trained 2 steps"), std::string::npos) << read_bytes(out);
  EXPECT_EQ(read_jsonl(run / "metrics.jsonl").size(), 2u);
  EXPECT_TRUE(fs::exists(run / "checkpoints" / "last" / "pretrained_model" / "model.safetensors"));
  const auto toml = read_bytes(run / "config.toml");
  EXPECT_NE(toml.find("steps = 2"), std::string::npos) << toml;
  EXPECT_NE(toml.find("init_seed = 4"), std::string::npos) << toml;
  const auto info = nlohmann::json::parse(read_bytes(run / "run.json"));
  const auto argv = info["invocations"][0]["command_line"].dump();
  EXPECT_NE(argv.find("--train.steps=2"), std::string::npos) << argv;

  const std::string typo = std::string(FIBERTUNE_CLI_PATH) + " train --config " + config.string() +
                           " --train.stepz=2 >" + out.string() + " 2>&1";
  EXPECT_NE(WEXITSTATUS(std::system(typo.c_str())), 0);
  EXPECT_NE(read_bytes(out).find("train.steps"), std::string::npos) << read_bytes(out);
}

// Presets and the example configs need no dataset or tokenizer: resolution only.
TEST(TrainConfig, PresetAppliesUnderExplicitKeys) {
  TrainOptions o;
  const fs::path file = fs::temp_directory_path() / ("fibertune_preset_" + std::to_string(::getpid()) + ".toml");
  std::ofstream(file) << "[optim]\nlr = 1e-4\n";
  // The preset is named last, yet the file's optim.lr and the override's batch size win.
  Config config = resolve_train_options({{ConfigSource::Kind::kFile, file.string()},
                                         {ConfigSource::Kind::kOverride, "data.batch_size=4"},
                                         {ConfigSource::Kind::kOverride, "train.preset=so101-pi05"}},
                                        o);
  fs::remove(file);
  const auto& row = protocol_preset("so101-pi05");
  EXPECT_EQ(o.preset, "so101-pi05");
  EXPECT_EQ(o.data.loader.batch_size, 4);
  EXPECT_EQ(o.grad_accum, row.accumulation);
  EXPECT_EQ(o.steps, row.steps);
  EXPECT_DOUBLE_EQ(o.optim.lr, 1e-4);
  EXPECT_DOUBLE_EQ(o.schedule.peak_lr, row.lr_peak);
  EXPECT_DOUBLE_EQ(o.schedule.decay_lr, row.lr_final);
  EXPECT_EQ(o.schedule.warmup_steps, row.lr_warmup_steps);
  EXPECT_EQ(o.schedule.decay_steps, row.steps);
  EXPECT_DOUBLE_EQ(o.objective.schedule.lambda_align, row.aux.lambda_align);
  EXPECT_EQ(o.objective.schedule.warmup_steps, row.aux.warmup_steps);
  EXPECT_EQ(o.objective.schedule.decay_start, row.aux.decay_start);
  EXPECT_TRUE(config.was_set("optim.lr"));
  EXPECT_FALSE(config.was_set("train.steps"));

  // The row's GPU count is not a setting: a run on fewer devices is told its effective batch.
  o.data.loader.batch_size = row.batch_size;
  EXPECT_EQ(effective_batch_warning(o, row.gpus), "");
  if (row.gpus > 1) {
    const auto warning = effective_batch_warning(o, 1);
    EXPECT_NE(warning.find("train.preset so101-pi05: the paper trains on"), std::string::npos) << warning;
    EXPECT_NE(warning.find("x 1 rank = "), std::string::npos) << warning;
  } else {
    EXPECT_NE(effective_batch_warning(o, 2).find("x 2 ranks = "), std::string::npos);
  }
  EXPECT_EQ(effective_batch_warning(TrainOptions{}, 1), "");

  TrainOptions oft;
  resolve_train_options({{ConfigSource::Kind::kOverride, "train.preset=libero-oft-general"}}, oft);
  EXPECT_EQ(oft.schedule.kind, LrScheduleKind::kConstant);
  EXPECT_EQ(oft.grad_accum, 1);
  EXPECT_EQ(oft.objective.schedule.decay_end, 20000);

  TrainOptions bad;
  const auto e = error_of([&] {
    resolve_train_options({{ConfigSource::Kind::kOverride, "train.preset=so-101"}}, bad);
  });
  EXPECT_NE(e.find("train.preset"), std::string::npos) << e;
  EXPECT_NE(e.find("so101-pi05"), std::string::npos) << e;
}

TEST(TrainConfig, ExampleConfigsResolve) {
  const fs::path configs = fs::path(FIBERTUNE_TEST_DATA_DIR).parent_path().parent_path() / "configs";
  TrainOptions libero;
  resolve_train_options({{ConfigSource::Kind::kFile, (configs / "pi05_libero.toml").string()}}, libero);
  EXPECT_EQ(libero.policy.name, "pi05");
  EXPECT_EQ(libero.policy.dtype, "bfloat16");
  EXPECT_EQ(libero.preset, "libero-pi05-adapted");
  EXPECT_EQ(libero.steps, 6000);
  EXPECT_EQ(libero.teacher.name, "radio-l");
  EXPECT_EQ(libero.objective.variant, Variant::kFiberTune);
  EXPECT_EQ(libero.device, "cuda");

  // The embedded benchmark: the fine-tune starts from the shipped base and teacher; the base
  // itself trains from scratch on the task loss.
  TrainOptions tiny;
  resolve_train_options({{ConfigSource::Kind::kFile, (configs / "pi05_mini_pickplace.toml").string()}}, tiny);
  EXPECT_EQ(tiny.policy.name, "pi05-mini");
  EXPECT_EQ(tiny.policy.pretrained, "assets/pi05_mini_sim_base");
  EXPECT_EQ(tiny.teacher.name, "radio-tiny");
  EXPECT_EQ(tiny.teacher.weights, "assets/radio_tiny_sim.safetensors");
  EXPECT_EQ(tiny.objective.variant, Variant::kFiberTune);
  EXPECT_EQ(tiny.data.loader.delta_action_dims, (std::vector<int64_t>{0, 1, 2, 3, 4}));
  EXPECT_EQ(tiny.device, "cpu");
  TrainOptions base;
  resolve_train_options({{ConfigSource::Kind::kFile, (configs / "pi05_mini_source.toml").string()}}, base);
  EXPECT_EQ(base.policy.name, "pi05-mini");
  EXPECT_TRUE(base.policy.pretrained.empty());
  EXPECT_EQ(base.objective.variant, Variant::kBaseline);
  EXPECT_EQ(base.data.loader.delta_action_dims, tiny.data.loader.delta_action_dims);
}

}  // namespace
}  // namespace fibertune
