#include "sim/expert.h"

#include <algorithm>
#include <cmath>
#include <numbers>

#include "core/error.h"
#include "sim/pickplace_env.h"
#include "sim/rng.h"
#include "sim/scene.h"

namespace fibertune::sim {
namespace {

// Nominal phase durations, seconds: wait, approach, descend, close, lift, carry, lower,
// release, retreat.
constexpr double kNominal[9] = {0.3, 1.2, 0.8, 0.5, 0.7, 1.3, 0.6, 0.4, 0.6};

// Minimum-jerk progress for tau in [0, 1].
double smooth(double tau) {
  tau = std::clamp(tau, 0.0, 1.0);
  return tau * tau * tau * (10 - 15 * tau + 6 * tau * tau);
}

Vec3 lerp(const Vec3& a, const Vec3& b, double s) {
  return {a[0] + (b[0] - a[0]) * s, a[1] + (b[1] - a[1]) * s, a[2] + (b[2] - a[2]) * s};
}

double yaw_of(const std::array<double, 4>& q) {
  // Heading of the cube's x axis about world z (w, x, y, z quaternion).
  return std::atan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] * q[2] + q[3] * q[3]));
}

}  // namespace

ScriptedExpert::ScriptedExpert(ExpertOptions options) : options_(options) {
  check(options_.control_hz > 0, "expert control_hz must be positive");
  check(options_.timing_jitter >= 0 && options_.timing_jitter < 0.5,
        "expert timing_jitter ", options_.timing_jitter, ": expected [0, 0.5)");
  reset(0);
}

void ScriptedExpert::reset(uint64_t seed) {
  Rng rng(derive_seed(seed, 7, 0));
  int64_t t = 0;
  for (int p = kWait; p < kHold; ++p) {
    const double scale = rng.uniform(1 - options_.timing_jitter, 1 + options_.timing_jitter);
    phase_start_[p] = t;
    t += std::max<int64_t>(1, std::llround(kNominal[p] * scale * options_.control_hz));
  }
  phase_start_[kHold] = t;
  started_ = false;
}

int64_t ScriptedExpert::planned_steps() const { return phase_start_[kHold]; }

void ScriptedExpert::update_anchors(const Observation& obs) {
  const auto& pv = obs.privileged;
  if (!started_) {
    check(obs.state.size() == static_cast<size_t>(kNumJoints), "expert: observation state has ",
          obs.state.size(), " values, expected ", kNumJoints);
    a_.start = pv.tool_pos;
    a_.start_roll = from_lerobot(4, obs.state[4]);
    a_.start_gripper = obs.state[5];
    for (int j = 0; j < 5; ++j) last_joints_[j] = from_lerobot(j, obs.state[j]);
    started_ = true;
  }
  Phase phase = kHold;
  for (int p = kWait; p <= kHold; ++p)
    if (obs.step >= phase_start_[p]) phase = static_cast<Phase>(p);

  if (phase <= kDescend) {
    // Until the jaw closes, track the block (it may have been nudged).
    const double yaw = yaw_of(pv.cube_quat);
    const double pan = std::atan2(pv.cube_pos[1], pv.cube_pos[0] - kPanAxisX);
    a_.grasp_roll = roll_for_cube(pan, yaw);
    const double open_dir = pan + std::numbers::pi / 2 - a_.grasp_roll;
    const double ax = pv.cube_pos[0] + options_.aim_offset * std::cos(open_dir);
    const double ay = pv.cube_pos[1] + options_.aim_offset * std::sin(open_dir);
    a_.above = {ax, ay, options_.approach_height};
    a_.grasp = {ax, ay, pv.cube_pos[2] + options_.grasp_above_center};
    a_.lifted = {ax, ay, options_.carry_height};
  }
  if (phase <= kCarry) {
    // Place so that the block, not the tool point, ends over the box centre: use the block's
    // offset in the jaw once it is held, the expected one before.
    Vec3 offset = {a_.grasp[0] - pv.cube_pos[0], a_.grasp[1] - pv.cube_pos[1],
                   options_.grasp_above_center};
    if (phase >= kLift)
      offset = {pv.tool_pos[0] - pv.cube_pos[0], pv.tool_pos[1] - pv.cube_pos[1],
                pv.tool_pos[2] - pv.cube_pos[2]};
    const double bx = pv.target_pos[0] + offset[0], by = pv.target_pos[1] + offset[1];
    a_.over_box = {bx, by, options_.carry_height};
    a_.release = {bx, by,
                  pv.target_pos[2] + options_.release_clearance + kCubeHalf + offset[2]};
    a_.retreat = {bx, by, options_.carry_height};
  }
}

std::array<float, 6> ScriptedExpert::target_at(int64_t step) const {
  // The action for step t is where the arm should be at the end of that step.
  const int64_t t = step + 1;
  Phase phase = kHold;
  for (int p = kWait; p <= kHold; ++p)
    if (t >= phase_start_[p]) phase = static_cast<Phase>(p);
  double s = 1;
  if (phase < kHold) {
    const double span = static_cast<double>(phase_start_[phase + 1] - phase_start_[phase]);
    s = smooth(static_cast<double>(t - phase_start_[phase]) / span);
  }
  const double open = options_.open_gripper;
  Vec3 p = a_.start;
  double roll = a_.grasp_roll, gripper = open;
  switch (phase) {
    case kWait:
      p = a_.start;
      roll = a_.start_roll;
      gripper = a_.start_gripper;
      break;
    case kApproach:
      p = lerp(a_.start, a_.above, s);
      roll = a_.start_roll + (a_.grasp_roll - a_.start_roll) * s;
      gripper = a_.start_gripper + (open - a_.start_gripper) * s;
      break;
    case kDescend: p = lerp(a_.above, a_.grasp, s); break;
    case kClose:
      p = a_.grasp;
      gripper = open * (1 - s);
      break;
    case kLift:
      p = lerp(a_.grasp, a_.lifted, s);
      gripper = 0;
      break;
    case kCarry:
      p = lerp(a_.lifted, a_.over_box, s);
      gripper = 0;
      break;
    case kLower:
      p = lerp(a_.over_box, a_.release, s);
      gripper = 0;
      break;
    case kRelease:
      p = a_.release;
      gripper = open * s;
      break;
    case kRetreat: p = lerp(a_.release, a_.retreat, s); break;
    case kHold: p = a_.retreat; break;
  }
  std::array<double, 5> q = last_joints_;
  if (auto ik = top_down_ik(p, 0.0)) {
    q = *ik;
    q[4] = roll;
    last_joints_ = q;
  }
  std::array<float, 6> out;
  for (int j = 0; j < 5; ++j) out[j] = to_lerobot(j, q[j]);
  out[5] = static_cast<float>(gripper);
  return out;
}

std::vector<std::array<float, 6>> ScriptedExpert::plan(const Observation& obs, int horizon) {
  check(horizon >= 1, "expert: horizon must be >= 1, got ", horizon);
  if (obs.step == 0) started_ = false;
  update_anchors(obs);
  std::vector<std::array<float, 6>> out;
  out.reserve(horizon);
  for (int i = 0; i < horizon; ++i) out.push_back(target_at(obs.step + i));
  return out;
}

}  // namespace fibertune::sim
