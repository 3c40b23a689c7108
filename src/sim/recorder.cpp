#include "sim/recorder.h"

#include <cmath>
#include <cstring>
#include <memory>
#include <numbers>

#include "core/error.h"
#include "core/log.h"
#include "data/lerobot/writer.h"
#include "sim/rng.h"

namespace fibertune::sim {
namespace {

uint64_t name_hash(const std::string& s) {
  uint64_t h = 0xcbf29ce484222325ull;  // FNV-1a
  for (unsigned char c : s) h = (h ^ c) * 0x100000001b3ull;
  return h;
}

std::vector<std::string> joint_feature_names() {
  std::vector<std::string> names;
  for (const char* j : kJointNames) names.push_back(std::string(j) + ".pos");
  return names;
}

// The executed joints stray from the expert's targets by an Ornstein-Uhlenbeck process
// (stationary std `std_deg` degrees, correlation time 0.4 s) while the recorded action stays the
// expert's target, so the demonstrations show how to return to the plan from nearby states
// (DART: Laskey et al. 2017, "DART: Noise Injection for Robust Imitation Learning"). The
// gripper is never perturbed.
class JointNoise {
 public:
  JointNoise(uint64_t seed, double std_deg, double control_hz)
      : rng_(derive_seed(seed, 11, 0)), std_(std_deg), keep_(std::exp(-1.0 / (0.4 * control_hz))) {}
  std::array<float, kNumJoints> apply(std::array<float, kNumJoints> action) {
    if (std_ <= 0) return action;
    for (int j = 0; j < kNumJoints - 1; ++j) {
      state_[j] = keep_ * state_[j] + std::sqrt(1 - keep_ * keep_) * std_ * gaussian();
      action[j] += static_cast<float>(state_[j]);
    }
    return action;
  }

 private:
  double gaussian() {  // Box-Muller on two uniforms in (0, 1]
    const double u = 1.0 - rng_.uniform(), v = rng_.uniform();
    return std::sqrt(-2.0 * std::log(u)) * std::cos(2.0 * std::numbers::pi * v);
  }
  Rng rng_;
  double std_, keep_;
  std::array<double, kNumJoints> state_{};
};

}  // namespace

uint64_t demonstration_seed(uint64_t base, const std::string& color, int64_t attempt) {
  return derive_seed(base, name_hash(color), static_cast<uint64_t>(attempt));
}

std::vector<FeatureSpec> demonstration_features(int width, int height, FeatureType camera_type) {
  std::vector<FeatureSpec> f;
  f.push_back({"observation.state", FeatureType::kFloat32, {kNumJoints}, joint_feature_names(), nullptr});
  f.push_back({"action", FeatureType::kFloat32, {kNumJoints}, joint_feature_names(), nullptr});
  for (const char* cam : {"observation.images.front", "observation.images.wrist"})
    f.push_back({cam, camera_type, {height, width, 3}, {"height", "width", "channels"}, nullptr});
  return f;
}

Episode record_episode(PickPlaceEnv& env, ScriptedExpert& expert, const std::string& color, uint64_t seed,
                       bool& success, double action_noise_deg) {
  env.set_condition(color);
  env.set_render(true);
  expert.reset(seed);
  eval::Observation obs = env.reset(seed);
  std::vector<std::vector<float>> states, actions;
  std::vector<eval::Image> front, wrist;
  JointNoise noise(seed, action_noise_deg, env.control_hz());
  eval::StepResult step;
  while (!step.done) {
    const auto a = expert.plan(obs, 1)[0];
    states.push_back(obs.state);
    actions.emplace_back(a.begin(), a.end());
    front.push_back(std::move(obs.images.at("front")));
    wrist.push_back(std::move(obs.images.at("wrist")));
    step = env.step(noise.apply(a));
    obs = std::move(step.observation);
  }
  success = env.stage_steps().success >= 0;

  const int64_t t = static_cast<int64_t>(states.size());
  Episode ep;
  ep.task = env.task();
  auto state = torch::empty({t, kNumJoints}, torch::kFloat32);
  auto action = torch::empty({t, kNumJoints}, torch::kFloat32);
  for (int64_t i = 0; i < t; ++i) {
    std::memcpy(state.data_ptr<float>() + i * kNumJoints, states[i].data(), kNumJoints * sizeof(float));
    std::memcpy(action.data_ptr<float>() + i * kNumJoints, actions[i].data(), kNumJoints * sizeof(float));
  }
  ep.features["observation.state"] = state;
  ep.features["action"] = action;
  const auto stack = [t](const std::vector<eval::Image>& images) {
    const int h = images.front().height, w = images.front().width;
    auto out = torch::empty({t, h, w, 3}, torch::kUInt8);
    for (int64_t i = 0; i < t; ++i)
      std::memcpy(out.data_ptr<uint8_t>() + i * h * w * 3, images[i].rgb.data(), images[i].rgb.size());
    return out;
  };
  ep.cameras["observation.images.front"] = stack(front);
  ep.cameras["observation.images.wrist"] = stack(wrist);
  return ep;
}

RecordSummary record_demonstrations(const RecordOptions& options) {
  check(options.episodes >= 1, "sim record: --episodes must be >= 1, got ", options.episodes);
  check(!options.colors.empty(), "sim record: no colours given");
  check(!options.out.empty(), "sim record: no output folder given");
  check(options.max_attempts_per_episode >= 1, "sim record: max attempts must be >= 1");
  check(options.steps_after_success >= 0, "sim record: steps after success must be >= 0");
  check(options.action_noise_deg >= 0 && options.action_noise_deg <= 10, "sim record: action noise ",
        options.action_noise_deg, " degrees: expected [0, 10]");
  PickPlaceOptions env_options = options.env;
  env_options.render = true;
  env_options.steps_after_success = options.steps_after_success;
  for (const auto& c : options.colors) find_color(env_options.palette, c);
  // One scene per distractor count (the count is part of the MJCF).
  std::vector<int> counts = options.distractor_counts;
  if (counts.empty()) counts.push_back(env_options.scene.num_distractors);
  std::vector<std::unique_ptr<PickPlaceEnv>> envs;
  for (int n : counts) {
    check(n >= 0 && n <= 4, "sim record: distractor count ", n, ": expected 0..4");
    PickPlaceOptions o = env_options;
    o.scene.num_distractors = n;
    envs.push_back(std::make_unique<PickPlaceEnv>(o));
  }
  const PickPlaceEnv& first = *envs.front();
  ExpertOptions expert_options = options.expert;
  expert_options.control_hz = first.control_hz();
  ScriptedExpert expert(expert_options);

  LeRobotWriterOptions wo;
  wo.fps = first.control_hz();
  wo.robot_type = "so101_follower";
  wo.video = options.video;
  wo.video.fps = static_cast<int>(std::lround(first.control_hz()));
  LeRobotWriter writer(
      options.out,
      demonstration_features(env_options.scene.image_width, env_options.scene.image_height, options.camera_type), wo);
  RecordSummary summary;
  std::vector<int64_t> next_attempt(options.colors.size(), 0);
  for (int64_t e = 0; e < options.episodes; ++e) {
    const size_t c = static_cast<size_t>(e) % options.colors.size();
    const std::string& color = options.colors[c];
    PickPlaceEnv& env = *envs[static_cast<size_t>(e) / options.colors.size() % envs.size()];
    bool success = false;
    for (int64_t tries = 0;; ++tries) {
      check(tries < options.max_attempts_per_episode, "sim record: the expert failed ",
            options.max_attempts_per_episode, " attempts in a row for colour ", color, " (episode ", e, ")");
      // Per colour, attempts draw consecutive seeds, independent of the other colours.
      const uint64_t seed = demonstration_seed(options.seed, color, next_attempt[c]++);
      Episode ep = record_episode(env, expert, color, seed, success, options.action_noise_deg);
      if (!success) {
        ++summary.failed_attempts;
        log_warn("sim record: expert failed episode ", e, " (", color, ", seed ", seed,
                 "); retrying with the next seed");
        continue;
      }
      writer.add_episode(ep);
      summary.frames += ep.length();
      break;
    }
    ++summary.episodes;
    if (options.progress) options.progress(e + 1, options.episodes);
  }
  writer.finish();
  return summary;
}

}  // namespace fibertune::sim
