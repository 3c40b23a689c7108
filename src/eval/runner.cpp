#include "eval/runner.h"

#include <algorithm>
#include <cmath>
#include <memory>
#include <optional>

#include <fmt/format.h>

#include "core/error.h"
#include "core/rng.h"
#include "eval/temporal_ensemble.h"
#include "eval/wilson.h"
#include "io/video/writer.h"

namespace fibertune::eval {
namespace {

uint64_t fnv1a(const std::string& s) {
  uint64_t h = 0xcbf29ce484222325ull;
  for (unsigned char c : s) h = (h ^ c) * 0x100000001b3ull;
  return h;
}

nlohmann::json counts_json(const StageCounts& c) {
  nlohmann::json j;
  j["trials"] = c.trials;
  const std::pair<const char*, int64_t> stages[] = {{"contact", c.contact}, {"lift", c.lift}, {"success", c.success}};
  for (const auto& [name, k] : stages) {
    const Interval ci = wilson_interval(k, c.trials);
    j[name] = {
        {"count", k}, {"rate", c.trials ? static_cast<double>(k) / c.trials : 0.0}, {"wilson95", {ci.lo, ci.hi}}};
  }
  return j;
}

// Front and wrist images side by side, [H, 2W, 3].
std::vector<uint8_t> side_by_side(const eval::Observation& obs, int& width, int& height) {
  const auto front = obs.images.find("front"), wrist = obs.images.find("wrist");
  check(front != obs.images.end() && wrist != obs.images.end() && front->second.height == wrist->second.height,
        "eval: rollout video needs front and wrist images of equal height");
  const auto& a = front->second;
  const auto& b = wrist->second;
  width = a.width + b.width;
  height = a.height;
  std::vector<uint8_t> out(static_cast<size_t>(width) * height * 3);
  for (int y = 0; y < height; ++y) {
    std::copy_n(a.rgb.data() + static_cast<size_t>(y) * a.width * 3, a.width * 3,
                out.data() + static_cast<size_t>(y) * width * 3);
    std::copy_n(b.rgb.data() + static_cast<size_t>(y) * b.width * 3, b.width * 3,
                out.data() + static_cast<size_t>(y) * width * 3 + a.width * 3);
  }
  return out;
}

}  // namespace

uint64_t trial_seed(uint64_t base, const std::string& condition, int64_t trial) {
  return splitmix64_mix(splitmix64_mix(base + kSplitMixGamma) ^ fnv1a(condition) ^
                        splitmix64_mix(static_cast<uint64_t>(trial) + 1));
}

void StageCounts::add(const TrialResult& t) {
  ++trials;
  contact += t.first_step.contact >= 0;
  lift += t.first_step.lift >= 0;
  success += t.first_step.success >= 0;
}

nlohmann::json EvalReport::to_json() const {
  nlohmann::json j;
  j["policy"] = policy;
  j["env"] = env;
  j["seed"] = options.seed;
  j["trials_per_condition"] = options.trials_per_condition;
  j["replan_steps"] = options.replan_steps;
  j["temporal_ensemble"] =
      options.temporal_ensemble ? nlohmann::json(*options.temporal_ensemble) : nlohmann::json(nullptr);
  j["conditions"] = options.conditions;
  j["held_out"] = options.held_out;
  for (const auto& [name, c] : per_condition) j["per_condition"][name] = counts_json(c);
  j["all"] = counts_json(all);
  j["in_distribution"] = counts_json(in_distribution);
  j["held_out_pooled"] = counts_json(held_out);
  auto& list = j["trials"] = nlohmann::json::array();
  for (const auto& t : trials) {
    nlohmann::json r = {{"condition", t.condition},
                        {"trial", t.trial},
                        {"seed", t.seed},
                        {"steps", t.steps},
                        {"first_contact_step", t.first_step.contact},
                        {"first_lift_step", t.first_step.lift},
                        {"first_success_step", t.first_step.success},
                        {"failure", t.failure}};
    if (!t.video.empty()) r["video"] = t.video;
    list.push_back(r);
  }
  return j;
}

void EvalReport::add(TrialResult trial) {
  const auto& held = options.held_out;
  const bool ood = std::find(held.begin(), held.end(), trial.condition) != held.end();
  per_condition[trial.condition].add(trial);
  all.add(trial);
  (ood ? held_out : in_distribution).add(trial);
  trials.push_back(std::move(trial));
}

EvalReport EvalReport::from_json(const nlohmann::json& j, const std::string& label) {
  const auto field = [&](const nlohmann::json& at, const char* key) -> const nlohmann::json& {
    check(at.is_object() && at.contains(key), label, ": eval report has no field '", key, "'");
    return at[key];
  };
  EvalReport r;
  try {
    r.policy = field(j, "policy").get<std::string>();
    r.env = field(j, "env").get<std::string>();
    r.options.seed = field(j, "seed").get<uint64_t>();
    r.options.trials_per_condition = field(j, "trials_per_condition").get<int>();
    r.options.replan_steps = field(j, "replan_steps").get<int>();
    // Reports written before temporal ensembling existed have no such field.
    if (j.contains("temporal_ensemble") && !j["temporal_ensemble"].is_null())
      r.options.temporal_ensemble = j["temporal_ensemble"].get<double>();
    r.options.conditions = field(j, "conditions").get<std::vector<std::string>>();
    r.options.held_out = field(j, "held_out").get<std::vector<std::string>>();
    for (const auto& t : field(j, "trials")) {
      TrialResult result;
      result.condition = field(t, "condition").get<std::string>();
      result.trial = field(t, "trial").get<int64_t>();
      result.seed = field(t, "seed").get<uint64_t>();
      result.steps = field(t, "steps").get<int64_t>();
      result.first_step = {field(t, "first_contact_step").get<int64_t>(), field(t, "first_lift_step").get<int64_t>(),
                           field(t, "first_success_step").get<int64_t>()};
      result.failure = field(t, "failure").get<std::string>();
      if (t.contains("video")) result.video = t["video"].get<std::string>();
      r.add(std::move(result));
    }
  } catch (const nlohmann::json::exception& e) {
    fail(label, ": eval report field of the wrong type (", e.what(), ")");
  }
  return r;
}

std::string EvalReport::table() const {
  constexpr const char* kRow = "{:<14} {:<8} {:<30} {:<30} {:<30}\n";
  std::string out = fmt::format(kRow, "condition", "split", "contact", "lift", "task success");
  const auto row = [&](const std::string& name, const std::string& split, const StageCounts& c) {
    out += fmt::format(kRow, name, split, format_rate(c.contact, c.trials), format_rate(c.lift, c.trials),
                       format_rate(c.success, c.trials));
  };
  for (const auto& name : options.conditions) {
    const bool ood = std::find(options.held_out.begin(), options.held_out.end(), name) != options.held_out.end();
    const auto it = per_condition.find(name);
    if (it != per_condition.end()) row(name, ood ? "OOD" : "ID", it->second);
  }
  row("all", "", all);
  if (in_distribution.trials) row("ID colours", "ID", in_distribution);
  if (held_out.trials) row("held-out", "OOD", held_out);
  return out;
}

namespace {

void check_options(const eval::Env& env, const RunnerOptions& options, const std::string& env_name) {
  check(!options.conditions.empty(), "eval: no conditions to evaluate");
  check(options.trials_per_condition >= 1, "eval: trials per condition must be >= 1, got ",
        options.trials_per_condition);
  check(options.replan_steps >= 1, "eval: replan steps must be >= 1, got ", options.replan_steps);
  check(options.videos_per_condition >= 0, "eval: videos per condition must be >= 0");
  const auto known = env.conditions();
  for (const auto& c : options.conditions)
    check(std::find(known.begin(), known.end(), c) != known.end(), "eval: unknown condition '", c, "' for env ",
          env_name);
  for (const auto& c : options.held_out)
    check(std::find(options.conditions.begin(), options.conditions.end(), c) != options.conditions.end(),
          "eval: held-out condition '", c, "' is not among the evaluated conditions");
}

// Saves an episode's frames as one video under options.video_dir, opened at the first frame.
class RolloutVideo {
 public:
  RolloutVideo(const RunnerOptions& options, const std::string& condition, int64_t trial, double fps)
      : path_(options.video_dir / (condition + "_" + std::to_string(trial) + ".mp4")),
        fps_(static_cast<int>(std::lround(fps))) {}
  void write(const eval::Observation& obs) {
    int w = 0, h = 0;
    frame_ = side_by_side(obs, w, h);
    if (!writer_) {
      std::filesystem::create_directories(path_.parent_path());
      video::WriterOptions vo;
      vo.fps = fps_;
      writer_.emplace(path_.string(), w, h, vo);
    }
    writer_->write(frame_);
  }
  std::string close() {
    if (!writer_) return "";
    writer_->close();
    return path_.string();
  }

 private:
  std::filesystem::path path_;
  int fps_;
  std::optional<video::Writer> writer_;
  std::vector<uint8_t> frame_;
};

// One episode: query a chunk, execute replan_steps of its actions (or of the temporal
// ensemble), repeat until the environment ends the episode.
TrialResult run_trial(eval::Env& env, Policy& policy, const RunnerOptions& options, const std::string& condition,
                      int64_t trial) {
  TrialResult result;
  result.condition = condition;
  result.trial = trial;
  result.seed = trial_seed(options.seed, condition, trial);
  const bool record = trial < options.videos_per_condition && !options.video_dir.empty();
  env.set_render(policy.needs_images() || record);
  policy.reset(result.seed);
  eval::Observation obs = env.reset(result.seed);
  std::optional<RolloutVideo> video;
  if (record) video.emplace(options, condition, trial, env.control_hz());
  if (video) video->write(obs);

  const int action_dim = env.action_dim();
  std::optional<TemporalEnsemble> ensemble;
  if (options.temporal_ensemble) ensemble.emplace(action_dim, *options.temporal_ensemble);
  eval::StepResult step;
  while (!step.done) {
    torch::Tensor chunk = policy.sample_actions(obs).to(torch::kFloat32).contiguous();
    check(chunk.dim() == 2 && chunk.size(0) >= 1 && chunk.size(1) == action_dim, "eval: policy ", policy.name(),
          " returned actions of shape ", chunk.sizes(), ", expected [horizon, ", action_dim, "]");
    const int64_t n = std::min<int64_t>(options.replan_steps, chunk.size(0));
    const float* a = chunk.data_ptr<float>();
    if (ensemble) ensemble->add(obs.step, {a, static_cast<size_t>(chunk.numel())}, chunk.size(0));
    std::vector<float> mixed;
    for (int64_t i = 0; i < n && !step.done; ++i) {
      std::span<const float> action(a + i * action_dim, action_dim);
      if (ensemble) action = mixed = ensemble->action(obs.step);
      step = env.step(action);
      obs = std::move(step.observation);
      if (video) video->write(obs);
    }
  }
  if (video) result.video = video->close();
  result.first_step = env.stage_steps();
  result.steps = obs.step;
  result.failure = result.first_step.success >= 0 ? "" : step.failure;
  return result;
}

}  // namespace

EvalReport run_evaluation(eval::Env& env, Policy& policy, const RunnerOptions& options, const std::string& env_name) {
  check_options(env, options, env_name);
  EvalReport report;
  report.policy = policy.name();
  report.env = env_name;
  report.options = options;
  report.options.progress = nullptr;
  const int64_t total = static_cast<int64_t>(options.conditions.size()) * options.trials_per_condition;
  int64_t finished = 0;
  for (const auto& condition : options.conditions) {
    env.set_condition(condition);
    for (int64_t trial = 0; trial < options.trials_per_condition; ++trial) {
      report.add(run_trial(env, policy, options, condition, trial));
      if (options.progress) options.progress(++finished, total);
    }
  }
  return report;
}

}  // namespace fibertune::eval
