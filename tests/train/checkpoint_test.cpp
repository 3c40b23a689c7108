// Training checkpoints (train/checkpoint.h): the JSON of the processor and the progress, the
// directory layout, `last` and keep_last, interrupted writes, and resolve_checkpoint. The
// mechanics run on a small policy of this file's own (any Policy works); `fibertune export` runs
// as a user runs it, on pi05-tiny checkpoints, and its output is reloaded with load_pi05.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <torch/torch.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <string>

#include <nlohmann/json.hpp>

#include "core/error.h"
#include "io/safetensors.h"
#include "models/pi05_weights.h"
#include "nn/tensor_file.h"
#include "support/test_support.h"
#include "train/checkpoint.h"

namespace fibertune {
namespace {

using testing::error_of;

namespace fs = std::filesystem;
using Json = nlohmann::json;

// A two-tensor policy: a float32 weight and a bfloat16 buffer, so that saving "each tensor in
// its own dtype" is observable. save_pretrained writes config.json + model.safetensors as a
// LeRobot policy does; `fail_save` makes it throw halfway (after model.safetensors).
class TinyPolicy : public PolicyModel {
 public:
  explicit TinyPolicy(int64_t seed) {
    torch::manual_seed(seed);
    module_.register_parameter("weight", torch::randn({3, 4}));
    module_.register_buffer("table", torch::randn({5}).to(torch::kBFloat16));
  }
  bool fail_save = false;

  std::string architecture() const override { return "tiny"; }
  std::string config_name() const override { return "tiny"; }
  torch::nn::Module& module() override { return module_; }
  std::vector<std::pair<std::string, torch::Tensor>> trainable_parameters() override { return {{"weight", weight()}}; }
  PolicyTrainOutput forward_train(const Batch&, const PolicyHook&, at::Generator&) override { return {}; }
  torch::Tensor sample_actions(const Batch&, at::Generator&) override { return {}; }
  int64_t image_size() const override { return 8; }
  int64_t max_cameras() const override { return 1; }
  int64_t horizon() const override { return 2; }
  int64_t max_action_dim() const override { return 4; }
  int64_t max_state_dim() const override { return 4; }
  std::pair<int64_t, int64_t> hook_shape(const PolicyHook&) const override { return {1, 3}; }
  void save_pretrained(const fs::path& dir, std::optional<torch::ScalarType> dtype) override {
    fs::create_directories(dir);
    std::vector<std::pair<std::string, torch::Tensor>> tensors;
    for (const auto& item : module_.named_parameters()) tensors.emplace_back(item.key(), item.value());
    for (const auto& item : module_.named_buffers()) tensors.emplace_back(item.key(), item.value());
    for (auto& [name, t] : tensors) t = dtype ? t.to(*dtype) : t;
    save_tensors(dir / "model.safetensors", tensors);
    if (fail_save) fail(dir.string(), ": simulated failure while saving");
    testing::write_bytes(dir / "config.json", R"({"type": "tiny"})");
  }
  torch::Device device() const override { return torch::kCPU; }
  void to(const torch::Device&) override {}

  torch::Tensor weight() { return module_.named_parameters()["weight"]; }

 private:
  torch::nn::Module module_;
};

FeatureStats some_stats(int64_t dim, double scale) {
  FeatureStats s;
  const auto base = torch::arange(dim, torch::kDouble) * scale;
  s.min = base - 1.0 / 3.0;  // values without a short decimal form
  s.max = base + std::acos(-1.0);
  s.mean = base * 0.1;
  s.std = base.abs() + 1e-7;
  s.count = torch::tensor({1234.0}, torch::kDouble);
  s.q01 = base - 0.99;
  s.q99 = base + 0.99;
  return s;  // q10, q50, q90 left undefined
}

PolicyProcessor some_processor() {
  PolicyProcessor p;
  p.policy.name = "pi05-tiny";
  p.policy.pretrained = "/models/pi05_base";
  p.policy.init_seed = 0xFFFFFFFFFFFFFFF1ULL;  // needs all 64 bits
  p.policy.tokenizer = "/models/tokenizer.model";
  p.policy.dtype = "bfloat16";
  p.policy.freeze_vision_encoder = true;
  p.policy.train_expert_only = false;
  p.policy.gradient_checkpointing = true;
  p.policy.discrete_state = false;
  p.cameras = {{"base_0_rgb", "observation.images.front"}, {"left_wrist_0_rgb", ""}};
  p.image_size = 224;
  p.state_key = "observation.state";
  p.action_key = "action";
  p.state_dim = 6;
  p.action_dim = 7;
  p.state_norm = NormMode::kMeanStd;
  p.action_norm = NormMode::kQuantiles;
  p.state_stats = some_stats(6, 0.7);
  p.action_stats = some_stats(7, -1.3);
  p.delta_action_dims = {0, 1, 2, 3, 4};
  p.fps = 30;
  p.robot_type = "so101";
  return p;
}

TrainingProgress some_progress(int64_t step) {
  TrainingProgress p;
  p.step = step;
  p.loader = {.seed = 1000, .epoch = 3, .batch_in_epoch = 17, .batch_size = 32, .epoch_frames = 4096};
  p.samples_seen = step * 32;
  p.seed = 0xFEDCBA9876543210ULL;
  p.metrics = {{"loss", 0.125}, {"lr", 2.5e-5}};
  return p;
}

void expect_same_stats(const FeatureStats& a, const FeatureStats& b) {
  for (const auto& name : stat_names()) {
    const auto& x = stat_by_name(a, name);
    const auto& y = stat_by_name(b, name);
    ASSERT_EQ(x.defined(), y.defined()) << name;
    if (!x.defined()) continue;
    EXPECT_EQ(x.scalar_type(), torch::kDouble) << name;
    EXPECT_TRUE(torch::equal(x, y.to(torch::kDouble))) << name << ": " << x << " vs " << y;
  }
}

void expect_same_processor(const PolicyProcessor& a, const PolicyProcessor& b) {
  EXPECT_EQ(a.policy.name, b.policy.name);
  EXPECT_EQ(a.policy.pretrained, b.policy.pretrained);
  EXPECT_EQ(a.policy.init_seed, b.policy.init_seed);
  EXPECT_EQ(a.policy.tokenizer, b.policy.tokenizer);
  EXPECT_EQ(a.policy.dtype, b.policy.dtype);
  EXPECT_EQ(a.policy.freeze_vision_encoder, b.policy.freeze_vision_encoder);
  EXPECT_EQ(a.policy.train_expert_only, b.policy.train_expert_only);
  EXPECT_EQ(a.policy.gradient_checkpointing, b.policy.gradient_checkpointing);
  EXPECT_EQ(a.policy.discrete_state, b.policy.discrete_state);
  ASSERT_EQ(a.cameras.size(), b.cameras.size());
  for (size_t i = 0; i < a.cameras.size(); ++i) {
    EXPECT_EQ(a.cameras[i].name, b.cameras[i].name);
    EXPECT_EQ(a.cameras[i].key, b.cameras[i].key);
  }
  EXPECT_EQ(a.image_size, b.image_size);
  EXPECT_EQ(a.state_key, b.state_key);
  EXPECT_EQ(a.action_key, b.action_key);
  EXPECT_EQ(a.state_dim, b.state_dim);
  EXPECT_EQ(a.action_dim, b.action_dim);
  EXPECT_EQ(a.state_norm, b.state_norm);
  EXPECT_EQ(a.action_norm, b.action_norm);
  expect_same_stats(a.state_stats, b.state_stats);
  expect_same_stats(a.action_stats, b.action_stats);
  EXPECT_EQ(a.delta_action_dims, b.delta_action_dims);
  EXPECT_EQ(a.fps, b.fps);
  EXPECT_EQ(a.robot_type, b.robot_type);
}

void expect_same_tensors(const std::map<std::string, torch::Tensor>& a, const std::map<std::string, torch::Tensor>& b) {
  ASSERT_EQ(a.size(), b.size());
  for (const auto& [name, t] : a) {
    ASSERT_TRUE(b.count(name)) << name;
    const auto& u = b.at(name);
    EXPECT_EQ(t.scalar_type(), u.scalar_type()) << name;
    EXPECT_EQ(t.sizes(), u.sizes()) << name;
    EXPECT_TRUE(torch::equal(t, u)) << name;  // bit for bit (NaN-free values)
  }
}

#define EXPECT_ERROR_HAS(expr, ...)                                                  \
  do {                                                                               \
    const std::string message_ = error_of([&] { (void)(expr); });                    \
    for (const std::string& part_ : std::initializer_list<std::string>{__VA_ARGS__}) \
      EXPECT_NE(message_.find(part_), std::string::npos) << message_;                \
    EXPECT_EQ(message_.find('\n'), std::string::npos) << message_;                   \
  } while (0)

TEST(CheckpointJson, ProcessorRoundTripsExactly) {
  const auto p = some_processor();
  const Json j = to_json(p);
  EXPECT_EQ(j["state_norm"], "MEAN_STD");
  EXPECT_EQ(j["action_norm"], "QUANTILES");
  EXPECT_EQ(j["state_stats"]["min"].size(), 6U);  // lists, as meta/stats.json has them
  EXPECT_FALSE(j["state_stats"].contains("q50"));
  // Through text, as the file holds it: doubles and the 64-bit seed survive exactly.
  const auto back = policy_processor_from_json(Json::parse(j.dump(2)), "proc.json");
  expect_same_processor(p, back);
  // float32 statistics are widened exactly.
  auto f = p;
  f.state_stats.mean = f.state_stats.mean.to(torch::kFloat);
  const auto wide = policy_processor_from_json(to_json(f), "proc.json");
  EXPECT_TRUE(torch::equal(wide.state_stats.mean, f.state_stats.mean.to(torch::kDouble)));
}

// Training saves processor_for(loader options); evaluation rebuilds its loader with
// loader_options_for(processor): every preprocessing field must come back as it went in.
TEST(CheckpointJson, ProcessorAndLoaderOptionsMirrorEachOther) {
  auto p = some_processor();
  p.policy.pretrained.clear();  // what a saved processor holds
  const LoaderOptions l = loader_options_for(p, /*action_horizon=*/7, /*max_state_dim=*/32, /*max_action_dim=*/16);
  EXPECT_EQ(l.action_horizon, 7);
  EXPECT_EQ(l.max_state_dim, 32);
  EXPECT_EQ(l.max_action_dim, 16);
  PolicyOptions policy = p.policy;
  policy.pretrained = "some/folder";  // not recorded: the weights travel beside the processor
  const auto back = processor_for(policy, l, p.state_dim, p.action_dim, p.fps, p.robot_type);
  EXPECT_TRUE(back.policy.pretrained.empty());
  expect_same_processor(p, back);
}

TEST(CheckpointJson, ProcessorErrorsNameFileAndField) {
  const Json good = to_json(some_processor());
  auto j = good;
  j.erase("state_dim");
  EXPECT_ERROR_HAS(policy_processor_from_json(j, "ck/proc.json"), "ck/proc.json", "'state_dim'");
  j = good;
  j["policy"].erase("dtype");
  EXPECT_ERROR_HAS(policy_processor_from_json(j, "ck/proc.json"), "ck/proc.json.policy", "'dtype'");
  j = good;
  j["action_norm"] = "ZSCORE";
  EXPECT_ERROR_HAS(policy_processor_from_json(j, "ck/proc.json"), "ck/proc.json.action_norm", "ZSCORE");
  j = good;
  j["action_stats"]["q01"] = Json::array({1, "x"});
  EXPECT_ERROR_HAS(policy_processor_from_json(j, "ck/proc.json"), "ck/proc.json.action_stats.q01");
  j = good;
  j["cameras"][1].erase("key");
  EXPECT_ERROR_HAS(policy_processor_from_json(j, "ck/proc.json"), "ck/proc.json.cameras[1]", "'key'");
  j = good;
  j["image_size"] = -3;
  EXPECT_ERROR_HAS(policy_processor_from_json(j, "ck/proc.json"), "ck/proc.json.image_size", "non-negative");
  j = good;
  j["version"] = 99;
  EXPECT_ERROR_HAS(policy_processor_from_json(j, "ck/proc.json"), "ck/proc.json.version", "99");
  j = good;
  j["delta_action_dims"] = Json::array({0, 6});  // the state has 6 values
  EXPECT_ERROR_HAS(policy_processor_from_json(j, "ck/proc.json"), "ck/proc.json.delta_action_dims", "dimension 6");
  j = good;
  j.erase("delta_action_dims");  // written before offsets existed: absolute actions
  EXPECT_TRUE(policy_processor_from_json(j, "ck/proc.json").delta_action_dims.empty());
  j = good;
  j["format"] = "something";
  EXPECT_ERROR_HAS(policy_processor_from_json(j, "ck/proc.json"), "ck/proc.json.format");
  // JSON cannot hold NaN: refused when writing, naming the statistic.
  auto p = some_processor();
  p.action_stats.std[2] = std::nan("");
  EXPECT_ERROR_HAS(to_json(p), "action_stats.std", "finite");
}

TEST(CheckpointJson, ProgressRoundTripsAndErrors) {
  const auto p = some_progress(500);
  const Json j = to_json(p);
  EXPECT_EQ(j["step"], 500);  // LeRobot's training_step.json key
  const auto back = training_progress_from_json(Json::parse(j.dump()), "ts.json");
  EXPECT_EQ(back.step, p.step);
  EXPECT_EQ(back.loader, p.loader);
  EXPECT_EQ(back.samples_seen, p.samples_seen);
  EXPECT_EQ(back.seed, p.seed);
  EXPECT_EQ(back.metrics, p.metrics);

  auto bad = j;
  bad["loader"].erase("epoch");
  EXPECT_ERROR_HAS(training_progress_from_json(bad, "run/ts.json"), "run/ts.json.loader", "'epoch'");
  bad = j;
  bad.erase("seed");
  EXPECT_ERROR_HAS(training_progress_from_json(bad, "run/ts.json"), "run/ts.json", "'seed'");
  bad = j;
  bad["step"] = "five";
  EXPECT_ERROR_HAS(training_progress_from_json(bad, "run/ts.json"), "run/ts.json.step");
}

class CheckpointFiles : public testing::TempDirTest {
 protected:
  // The processor names a tokenizer outside the run, as a training config does.
  void SetUp() override {
    TempDirTest::SetUp();
    testing::write_bytes(dir_ / "tokenizer_source.model", "sentencepiece bytes");
    processor_.policy.tokenizer = dir_ / "tokenizer_source.model";
  }
  fs::path run() const { return dir_ / "run"; }
  fs::path checkpoints() const { return dir_ / "run" / "checkpoints"; }

  fs::path write(TinyPolicy& policy, int64_t step, int keep_last,
                 const std::map<std::string, torch::Tensor>* objective = nullptr) {
    CheckpointWrite w;
    w.policy = &policy;
    w.processor = &processor_;
    w.optimizer = &optimizer_;
    w.objective = objective;
    w.progress = some_progress(step);
    return write_checkpoint(run(), w, keep_last);
  }
  std::string last_target() const { return fs::read_symlink(checkpoints() / "last").string(); }
  std::vector<std::string> entries() const {
    std::vector<std::string> names;
    for (const auto& e : fs::directory_iterator(checkpoints())) names.push_back(e.path().filename().string());
    std::sort(names.begin(), names.end());
    return names;
  }

  PolicyProcessor processor_ = some_processor();
  std::map<std::string, torch::Tensor> optimizer_ = {
      {"step", torch::tensor(7, torch::kLong)},
      {"exp_avg.proj.weight", torch::randn({3, 4})},
      {"exp_avg_sq.proj.weight", torch::rand({3, 4}) * 1e-30},  // tiny values survive bit for bit
      {"param_step.proj.weight", torch::tensor(7, torch::kLong)},
  };
};

TEST_F(CheckpointFiles, WriteReadRoundTrip) {
  TinyPolicy policy(1);
  const std::map<std::string, torch::Tensor> objective = {
      {"probe.weight", torch::randn({4, 3}, torch::kDouble)},
      {"adapter.matrix", torch::randn({2, 2}).to(torch::kBFloat16)},
      {"probe.count", torch::tensor({3}, torch::kInt)},
  };
  const auto dir = write(policy, 500, 2, &objective);
  EXPECT_EQ(dir, checkpoints() / "000500");
  for (const auto* part : {"pretrained_model/config.json", "pretrained_model/model.safetensors",
                           "pretrained_model/fibertune_processor.json", "training_state/training_step.json",
                           "training_state/optimizer_state.safetensors", "training_state/objective_state.safetensors"})
    EXPECT_TRUE(fs::is_regular_file(dir / part)) << part;
  EXPECT_TRUE(fs::is_symlink(checkpoints() / "last"));
  EXPECT_EQ(last_target(), "000500");  // relative: the run directory can move
  EXPECT_EQ(entries(), (std::vector<std::string>{"000500", "last"}));

  const auto read = read_checkpoint(run());
  EXPECT_EQ(read.dir, fs::canonical(dir));
  EXPECT_EQ(read.pretrained_model, fs::canonical(dir) / "pretrained_model");
  // The tokenizer travels inside the checkpoint, named relatively, and is read from there.
  EXPECT_EQ(
      Json::parse(testing::read_bytes(dir / "pretrained_model" / "fibertune_processor.json"))["policy"]["tokenizer"],
      "tokenizer.model");
  EXPECT_EQ(read.processor.policy.tokenizer, read.pretrained_model / "tokenizer.model");
  EXPECT_EQ(testing::read_bytes(read.processor.policy.tokenizer), "sentencepiece bytes");
  auto expected = processor_;
  expected.policy.tokenizer = read.processor.policy.tokenizer;
  expect_same_processor(expected, read.processor);
  EXPECT_EQ(read.progress.step, 500);
  EXPECT_EQ(read.progress.loader, some_progress(500).loader);
  EXPECT_EQ(read.progress.seed, some_progress(500).seed);
  EXPECT_EQ(read.progress.metrics, some_progress(500).metrics);
  expect_same_tensors(optimizer_, read.optimizer);
  expect_same_tensors(objective, read.objective);

  // The weights, each in its own dtype (float32 parameter, bf16 buffer).
  const auto weights = load_tensors(read.pretrained_model / "model.safetensors");
  expect_same_tensors({{"weight", policy.weight()}, {"table", policy.module().named_buffers()["table"]}}, weights);

  const auto light = read_checkpoint(run(), /*training_state=*/false);
  EXPECT_TRUE(light.optimizer.empty());
  EXPECT_TRUE(light.objective.empty());
  EXPECT_EQ(light.progress.step, 500);
}

TEST_F(CheckpointFiles, BaselineHasNoObjectiveState) {
  TinyPolicy policy(2);
  const auto dir = write(policy, 3, 0);
  EXPECT_FALSE(fs::exists(dir / "training_state" / "objective_state.safetensors"));
  const auto read = read_checkpoint(dir);
  EXPECT_TRUE(read.objective.empty());
  expect_same_tensors(optimizer_, read.optimizer);
}

TEST_F(CheckpointFiles, LastFollowsTheNewestAndKeepLastPrunes) {
  TinyPolicy policy(3);
  write(policy, 100, 2);
  write(policy, 200, 2);
  EXPECT_EQ(entries(), (std::vector<std::string>{"000100", "000200", "last"}));
  write(policy, 300, 2);
  EXPECT_EQ(entries(), (std::vector<std::string>{"000200", "000300", "last"}));
  EXPECT_EQ(last_target(), "000300");
  EXPECT_EQ(read_checkpoint(run(), false).progress.step, 300);
  // keep_last <= 0 keeps everything; names widen past 6 digits and prune by number, not text.
  write(policy, 1234567, 0);
  write(policy, 400, 0);
  EXPECT_EQ(entries(), (std::vector<std::string>{"000200", "000300", "000400", "1234567", "last"}));
  EXPECT_EQ(last_target(), "000400");  // the newest written, whatever its number
  write(policy, 500, 2);
  // Keeps the two highest steps and never the one just written.
  EXPECT_EQ(entries(), (std::vector<std::string>{"000500", "1234567", "last"}));
}

TEST_F(CheckpointFiles, RewritingAStepReplacesIt) {
  TinyPolicy a(4), b(5);
  write(a, 100, 2);
  write(b, 100, 2);
  EXPECT_EQ(entries(), (std::vector<std::string>{"000100", "last"}));
  const auto w = load_tensors(resolve_checkpoint(run()) / "pretrained_model" / "model.safetensors");
  EXPECT_TRUE(torch::equal(w.at("weight"), b.weight()));
}

TEST_F(CheckpointFiles, InterruptedWriteLeavesLastIntact) {
  TinyPolicy policy(6);
  const auto first = write(policy, 100, 2);
  // A crash while writing step 200: only part of its .partial directory exists.
  fs::create_directories(checkpoints() / "000200.partial" / "pretrained_model");
  testing::write_bytes(checkpoints() / "000200.partial" / "pretrained_model" / "model.safetensors", "trunc");
  EXPECT_EQ(resolve_checkpoint(run()), fs::canonical(first));
  EXPECT_EQ(read_checkpoint(run(), false).progress.step, 100);
  EXPECT_ERROR_HAS(resolve_checkpoint(checkpoints() / "000200.partial"), "000200.partial", "incomplete");

  // A write that fails inside save_pretrained: the error surfaces, nothing else changes.
  policy.fail_save = true;
  EXPECT_ERROR_HAS(write(policy, 300, 1), "simulated failure");
  EXPECT_EQ(last_target(), "000100");
  EXPECT_FALSE(fs::exists(checkpoints() / "000300"));
  EXPECT_FALSE(fs::exists(checkpoints() / "000300.partial"));
  EXPECT_TRUE(fs::exists(checkpoints() / "000100"));  // keep_last=1 did not prune on failure

  // The next good write completes and clears the leftover.
  policy.fail_save = false;
  write(policy, 200, 2);
  EXPECT_EQ(entries(), (std::vector<std::string>{"000100", "000200", "last"}));
}

TEST_F(CheckpointFiles, LastAsADirectoryIsRefusedBeforeWriting) {
  fs::create_directories(checkpoints() / "last");
  TinyPolicy policy(9);
  EXPECT_ERROR_HAS(write(policy, 100, 2), "checkpoints/last", "is a directory");
  EXPECT_EQ(entries(), (std::vector<std::string>{"last"}));
}

TEST_F(CheckpointFiles, ResolveAcceptsEveryDocumentedPath) {
  TinyPolicy policy(7);
  write(policy, 100, 0);
  const auto dir = fs::canonical(write(policy, 200, 0));
  EXPECT_EQ(resolve_checkpoint(run()), dir);
  EXPECT_EQ(resolve_checkpoint(checkpoints()), dir);
  EXPECT_EQ(resolve_checkpoint(checkpoints() / "last"), dir);
  EXPECT_EQ(resolve_checkpoint(checkpoints() / "000200"), dir);
  EXPECT_EQ(resolve_checkpoint(checkpoints() / "000100"), fs::canonical(checkpoints() / "000100"));
  EXPECT_EQ(resolve_checkpoint(checkpoints() / "000100" / "pretrained_model"), fs::canonical(checkpoints() / "000100"));
  EXPECT_EQ(resolve_checkpoint(checkpoints() / "000200" / "pretrained_model/"), dir);
  EXPECT_EQ(resolve_checkpoint(run().string() + "/"), dir);
}

TEST_F(CheckpointFiles, ResolveErrorsNameThePath) {
  EXPECT_ERROR_HAS(resolve_checkpoint(dir_ / "nope"), "nope", "does not exist");
  testing::write_bytes(dir_ / "file", "x");
  EXPECT_ERROR_HAS(resolve_checkpoint(dir_ / "file"), "file", "found a file");
  EXPECT_ERROR_HAS(resolve_checkpoint(dir_), dir_.string(), "not a checkpoint");
  fs::create_directories(checkpoints());
  EXPECT_ERROR_HAS(resolve_checkpoint(run()), "run", "no complete checkpoint");

  TinyPolicy policy(8);
  const auto step = write(policy, 100, 0);
  fs::remove(step / "training_state" / "training_step.json");
  EXPECT_ERROR_HAS(resolve_checkpoint(step), "000100", "training_state/training_step.json");
  EXPECT_ERROR_HAS(resolve_checkpoint(run()), "last", "lacks training_state/training_step.json");
  EXPECT_ERROR_HAS(resolve_checkpoint(step / "pretrained_model"), "pretrained_model", "lacks");
  fs::remove_all(step);
  EXPECT_ERROR_HAS(resolve_checkpoint(run()), "last", "000100", "does not exist");
  EXPECT_ERROR_HAS(read_checkpoint(checkpoints()), "last");

  // `last` from a stranger's run may only name a sibling step folder.
  const auto outside = dir_ / "elsewhere";
  fs::create_directories(outside);
  fs::remove(checkpoints() / "last");
  fs::create_directory_symlink(outside, checkpoints() / "last");
  EXPECT_ERROR_HAS(resolve_checkpoint(run()), "last", "link target", "absolute");
  fs::remove(checkpoints() / "last");
  fs::create_directory_symlink("../../elsewhere", checkpoints() / "last");
  EXPECT_ERROR_HAS(resolve_checkpoint(run()), "last", "climbs out with '..'");
  fs::remove(checkpoints() / "last");

  // A processor's tokenizer must lie inside the checkpoint.
  const auto again = write(policy, 300, 0);
  const auto processor_file = again / "pretrained_model" / "fibertune_processor.json";
  auto json = Json::parse(testing::read_bytes(processor_file));
  json["policy"]["tokenizer"] = "/etc/passwd";
  testing::write_bytes(processor_file, json.dump());
  EXPECT_ERROR_HAS(read_checkpoint(run()), "fibertune_processor.json.policy.tokenizer", "is absolute");
  json["policy"]["tokenizer"] = "../../../tokenizer_source.model";
  testing::write_bytes(processor_file, json.dump());
  EXPECT_ERROR_HAS(read_checkpoint(run()), "fibertune_processor.json.policy.tokenizer", "climbs out with '..'");
  fs::remove(again / "pretrained_model" / "tokenizer.model");
  fs::create_symlink(dir_ / "tokenizer_source.model", again / "pretrained_model" / "tokenizer.model");
  json["policy"]["tokenizer"] = "tokenizer.model";
  testing::write_bytes(processor_file, json.dump());
  EXPECT_ERROR_HAS(read_checkpoint(run()), "fibertune_processor.json.policy.tokenizer");

  // A corrupt processor file names itself.
  testing::write_bytes(again / "pretrained_model" / "fibertune_processor.json", "{\"format\": 1");
  EXPECT_ERROR_HAS(read_checkpoint(run()), "fibertune_processor.json", "not valid JSON");
}

// ---- fibertune export ------------------------------------------------------------------------

struct CliResult {
  int exit_code;
  std::string out, err;
};

class ExportCli : public CheckpointFiles {
 protected:
  CliResult run_cli(const std::string& args) {
    const auto out = dir_ / "stdout", err = dir_ / "stderr";
    const std::string cmd =
        std::string(FIBERTUNE_CLI_PATH) + " --threads 1 export " + args + " >" + out.string() + " 2>" + err.string();
    const int status = std::system(cmd.c_str());
    return {WEXITSTATUS(status), testing::read_bytes(out), testing::read_bytes(err)};
  }

  // A pi05-tiny checkpoint whose every parameter is random (a fresh model's norms and adaRMS
  // denses are zero, which would hide a dropped or swapped tensor). dtype "bfloat16" gives
  // LeRobot's mixed precision: bf16 with float32 modules.
  std::unique_ptr<PolicyModel> write_tiny_checkpoint(const std::string& dtype) {
    processor_.policy = PolicyOptions{};
    processor_.policy.name = "pi05-tiny";
    processor_.policy.init_seed = 5;
    processor_.policy.dtype = dtype;
    auto policy = make_policy(processor_.policy);
    {
      torch::NoGradGuard no_grad;
      auto gen = make_generator(9);
      for (auto& t : policy->module().parameters())
        t.copy_(torch::randn(t.sizes(), gen, torch::kFloat).mul_(0.5).to(t.scalar_type()));
    }
    CheckpointWrite w;
    w.policy = policy.get();
    w.processor = &processor_;
    w.optimizer = &optimizer_;
    w.progress = some_progress(40);
    write_checkpoint(run(), w, 2);
    return policy;
  }

  // Every parameter of the reloaded export equals the policy's, after `dtype`'s rounding.
  void expect_reload_matches(PolicyModel& policy, const fs::path& out, torch::ScalarType dtype) {
    auto loaded = load_pi05(out);
    auto reloaded = loaded->named_parameters(true);
    const auto original = policy.module().named_parameters(true);
    ASSERT_EQ(reloaded.size(), original.size());
    for (const auto& item : original) {
      ASSERT_TRUE(reloaded.contains(item.key())) << item.key();
      const auto expected = item.value().detach().to(dtype).to(torch::kFloat);
      EXPECT_TRUE(torch::equal(reloaded[item.key()], expected)) << item.key();
    }
    const auto file = safetensors::File::open(out / "model.safetensors");
    for (const auto& t : file.tensors()) EXPECT_EQ(t.dtype, to_dtype(dtype, t.name)) << t.name;
  }

  std::vector<std::string> files_in(const fs::path& dir) const {
    std::vector<std::string> names;
    for (const auto& e : fs::directory_iterator(dir)) names.push_back(e.path().filename().string());
    std::sort(names.begin(), names.end());
    return names;
  }
};

TEST_F(ExportCli, Float32AndBfloat16ReloadBitExactly) {
  auto policy = write_tiny_checkpoint("float32");
  const auto out = dir_ / "deploy";
  auto r = run_cli("--checkpoint " + run().string() + " --format lerobot --out " + out.string() + " --dtype float32");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(std::count(r.out.begin(), r.out.end(), '\n'), 1) << r.out;
  EXPECT_NE(r.out.find(out.string()), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("step 40"), std::string::npos) << r.out;
  // The policy and its processor; the training state stays behind; no temporary folder is left.
  EXPECT_EQ(files_in(out), (std::vector<std::string>{"config.json", "fibertune_processor.json", "model.safetensors"}));
  EXPECT_EQ(files_in(dir_), (std::vector<std::string>{"deploy", "run", "stderr", "stdout", "tokenizer_source.model"}));
  expect_reload_matches(*policy, out, torch::kFloat);
  const auto processor =
      policy_processor_from_json(Json::parse(testing::read_bytes(out / "fibertune_processor.json")), "export");
  expect_same_processor(processor_, processor);

  // bf16 over the same folder: refused without --force, then replaced with it.
  r = run_cli("--checkpoint " + run().string() + " --out " + out.string() + " --dtype bfloat16");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find(out.string() + ": exists and is not empty (--force replaces it)"), std::string::npos) << r.err;
  expect_reload_matches(*policy, out, torch::kFloat);  // untouched
  r = run_cli("--checkpoint " + (run() / "checkpoints" / "000040" / "pretrained_model").string() + " --out " +
              out.string() + " --dtype bfloat16 --force");
  ASSERT_EQ(r.exit_code, 0) << r.err;
  expect_reload_matches(*policy, out, torch::kBFloat16);
  EXPECT_EQ(files_in(dir_), (std::vector<std::string>{"deploy", "run", "stderr", "stdout", "tokenizer_source.model"}));

  // The exported folder is a policy folder: read for inference it is its own checkpoint.
  EXPECT_TRUE(is_policy_folder(out));
  const auto read = read_checkpoint(out, /*training_state=*/false);
  EXPECT_EQ(read.dir, fs::canonical(out));
  EXPECT_EQ(read.pretrained_model, fs::canonical(out));
  expect_same_processor(processor_, read.processor);
  EXPECT_EQ(read.progress.step, 0);
  // Training state is never read from one (resuming needs a checkpoint).
  EXPECT_NE(testing::error_of([&] { read_checkpoint(out, /*training_state=*/true); }).find("not a checkpoint"),
            std::string::npos);
}

TEST_F(ExportCli, KeepPreservesMixedPrecisionBytes) {
  write_tiny_checkpoint("bfloat16");
  const auto out = dir_ / "deploy";
  fs::create_directories(out);  // an empty folder is fine
  const auto r = run_cli("--checkpoint " + checkpoints().string() + " --out " + out.string());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  // Byte for byte the checkpoint's tensors: the same names, dtypes (bf16 and float32), shapes.
  const auto a = safetensors::File::open(checkpoints() / "last" / "pretrained_model" / "model.safetensors");
  const auto b = safetensors::File::open(out / "model.safetensors");
  ASSERT_EQ(a.tensors().size(), b.tensors().size());
  std::set<safetensors::DType> dtypes;
  for (const auto& t : a.tensors()) {
    const auto* u = b.find(t.name);
    ASSERT_NE(u, nullptr) << t.name;
    EXPECT_EQ(t.dtype, u->dtype) << t.name;
    EXPECT_EQ(t.shape, u->shape) << t.name;
    const auto x = a.bytes(t), y = b.bytes(*u);
    EXPECT_TRUE(x.size() == y.size() && std::equal(x.begin(), x.end(), y.begin())) << t.name;
    dtypes.insert(t.dtype);
  }
  EXPECT_EQ(dtypes, (std::set<safetensors::DType>{safetensors::DType::kF32, safetensors::DType::kBF16}));
}

TEST_F(ExportCli, ErrorsAreOneLine) {
  const auto out = dir_ / "deploy";
  auto r = run_cli("--checkpoint " + (dir_ / "missing").string() + " --out " + out.string());
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_EQ(r.err,
            "fibertune: error: " + (dir_ / "missing").string() + ": no such checkpoint (the path does not exist)\n");
  r = run_cli("--checkpoint " + dir_.string() + " --out " + out.string() + " --format onnx");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_EQ(r.err, "fibertune: error: unknown --format 'onnx' (available: lerobot)\n");
  EXPECT_FALSE(fs::exists(out));
}

}  // namespace
}  // namespace fibertune
