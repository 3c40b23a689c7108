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
// release, retreat. No phase holds the arm still while time alone decides what comes next: a
// policy that sees one frame cannot tell how long it has waited, so a demonstrated pause
// teaches it to wait for a moment it cannot observe. It then creeps (replanning every few
// steps, each new chunk starts with the pause again). So the wait is one step, and the close
// ends as soon as the jaw stops on the block (ScriptedExpert::lift_when_gripped).
constexpr double kNominal[9] = {0.0, 1.2, 0.8, 0.5, 0.7, 1.3, 0.6, 0.4, 0.6};

// The jaw counts as stopped on the block when its state fell by less than this per step while
// the command was at least kGripLead below it (LeRobot gripper units).
constexpr double kStalledRate = 0.3, kGripLead = 3.0;

// Minimum-jerk progress for tau in [0, 1].
double smooth(double tau) {
  tau = std::clamp(tau, 0.0, 1.0);
  return tau * tau * tau * (10 - 15 * tau + 6 * tau * tau);
}

// Progress that starts at full speed and comes to rest, for tau in [0, 1]. The lift, carry
// and lower use it: from rest at the grasp a minimum-jerk lift rises by a millimetre in its
// first five steps, too little for a single-frame policy to see, so a policy replanning every
// few steps kept predicting the lift's first steps again and crept upward at a millimetre a
// chunk (the same held at the top of the lift and over the box).
double ease_out(double tau) {
  tau = std::clamp(tau, 0.0, 1.0);
  return 1 - (1 - tau) * (1 - tau);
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
  check(options_.timing_jitter >= 0 && options_.timing_jitter < 0.5, "expert timing_jitter ", options_.timing_jitter,
        ": expected [0, 0.5)");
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
  nominal_start_ = phase_start_;
  started_ = false;
  last_gripper_step_ = -1;
}

double ScriptedExpert::close_command(int64_t step) const {
  const int64_t t = step + 1;
  const double span = static_cast<double>(phase_start_[kLift] - phase_start_[kClose]);
  return options_.open_gripper * (1 - smooth(static_cast<double>(t - phase_start_[kClose]) / span));
}

void ScriptedExpert::lift_when_gripped(const eval::Observation& obs, Phase phase) {
  const double gripper = obs.state[5];
  const int64_t since = obs.step - last_gripper_step_;
  if (phase == kClose && last_gripper_step_ >= phase_start_[kClose] && since >= 1) {
    const bool stalled = (last_gripper_ - gripper) / static_cast<double>(since) < kStalledRate &&
                         close_command(obs.step - 1) < gripper - kGripLead;
    // Start the lift with this step's action, and every later phase as much earlier.
    const int64_t shift = phase_start_[kLift] - (obs.step + 1);
    if (stalled && shift > 0)
      for (int p = kLift; p <= kHold; ++p) phase_start_[p] -= shift;
  }
  last_gripper_ = gripper;
  last_gripper_step_ = obs.step;
}

int64_t ScriptedExpert::planned_steps() const { return phase_start_[kHold]; }

void ScriptedExpert::update_anchors(const eval::Observation& obs) {
  const auto& pv = obs.privileged;
  if (!started_) {
    check(obs.state.size() == static_cast<size_t>(kNumJoints), "expert: observation state has ", obs.state.size(),
          " values, expected ", kNumJoints);
    a_.start = pv.tool_pos;
    a_.start_roll = from_lerobot(4, obs.state[4]);
    a_.start_gripper = obs.state[5];
    for (int j = 0; j < 5; ++j) last_joints_[j] = from_lerobot(j, obs.state[j]);
    started_ = true;
  }
  Phase phase = kHold;
  for (int p = kWait; p <= kHold; ++p)
    if (obs.step >= phase_start_[p]) phase = static_cast<Phase>(p);
  lift_when_gripped(obs, phase);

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
    Vec3 offset = {a_.grasp[0] - pv.cube_pos[0], a_.grasp[1] - pv.cube_pos[1], options_.grasp_above_center};
    if (phase >= kLift)
      offset = {pv.tool_pos[0] - pv.cube_pos[0], pv.tool_pos[1] - pv.cube_pos[1], pv.tool_pos[2] - pv.cube_pos[2]};
    const double bx = pv.target_pos[0] + offset[0], by = pv.target_pos[1] + offset[1];
    a_.over_box = {bx, by, options_.carry_height};
    a_.release = {bx, by, pv.target_pos[2] + options_.release_clearance + kCubeHalf + offset[2]};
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
    const double tau = static_cast<double>(t - phase_start_[phase]) / span;
    s = phase == kLift || phase == kCarry || phase == kLower ? ease_out(tau) : smooth(tau);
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

std::vector<std::array<float, 6>> ScriptedExpert::plan(const eval::Observation& obs, int horizon) {
  check(horizon >= 1, "expert: horizon must be >= 1, got ", horizon);
  if (obs.step == 0) {  // a new episode without reset(): same durations, nothing carried over
    started_ = false;
    phase_start_ = nominal_start_;
    last_gripper_step_ = -1;
  }
  update_anchors(obs);
  std::vector<std::array<float, 6>> out;
  out.reserve(horizon);
  for (int i = 0; i < horizon; ++i) out.push_back(target_at(obs.step + i));
  return out;
}

}  // namespace fibertune::sim
