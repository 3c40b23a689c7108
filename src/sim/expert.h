// The scripted pick-place expert: approach the block from above, grasp, lift, carry, place in
// the box, release and retreat, by closed-form inverse kinematics on minimum-jerk tool paths.
// It reads the simulator's ground truth (Observation::privileged), not the cameras, and its
// phase durations are drawn from the episode seed so demonstrations do not all share one
// timing; the close ends when the jaw has stopped on the block. The recorder uses it for
// demonstrations, the evaluator as the ceiling policy.
#pragma once

#include <array>
#include <cstdint>
#include <vector>

#include "eval/env.h"
#include "sim/kinematics.h"

namespace fibertune::sim {

struct ExpertOptions {
  double control_hz = 30;
  double timing_jitter = 0.2;     // each phase lasts nominal * U(1 - j, 1 + j)
  double open_gripper = 45;       // LeRobot units (0 closed .. 100 open)
  double approach_height = 0.06;  // tool point above the table before descending, m
  double carry_height = 0.065;
  double grasp_above_center = 0.004;  // tool point above the cube centre when closing
  double release_clearance = 0.023;   // cube bottom above the box floor when opening
  // Aim this far from the cube centre along the jaw's opening direction. The fixed pad's
  // inner face is 1.5 mm beyond a 2.5 cm cube's face when the tool point is centred, so aim
  // toward the fixed jaw; closing then slides the cube against it. The grasp holds for aims
  // from -16 to +5 mm (measured over 100 episodes an aim; tests/sim/sim_test.cpp checks the
  // inner edges): aim at the middle, so that a policy imitating the aim has the most room for
  // error on either side.
  double aim_offset = -0.005;
};

class ScriptedExpert {
 public:
  explicit ScriptedExpert(ExpertOptions options = {});

  // Starts an episode: draws the phase durations from `seed`.
  void reset(uint64_t seed);
  // Joint targets (LeRobot units) for control steps obs.step .. obs.step + horizon - 1, from
  // the observed joint state and ground truth; [horizon][6].
  std::vector<std::array<float, 6>> plan(const eval::Observation& obs, int horizon);
  // Nominal episode length in control steps for the drawn durations.
  int64_t planned_steps() const;

 private:
  enum Phase { kWait, kApproach, kDescend, kClose, kLift, kCarry, kLower, kRelease, kRetreat, kHold };
  struct Anchors {
    Vec3 start{}, above{}, grasp{}, lifted{}, over_box{}, release{}, retreat{};
    double start_roll = 0, grasp_roll = 0;
    double start_gripper = 0;
  };
  void update_anchors(const eval::Observation& obs);
  // Ends the close phase once the jaw has stopped on the block (its state no longer falls
  // although the command is below it), moving the lift and every later phase earlier.
  void lift_when_gripped(const eval::Observation& obs, Phase phase);
  // The gripper command of the close phase at control step `step`.
  double close_command(int64_t step) const;
  std::array<float, 6> target_at(int64_t step) const;

  ExpertOptions options_;
  std::array<int64_t, kHold + 1> phase_start_{};    // control step each phase begins
  std::array<int64_t, kHold + 1> nominal_start_{};  // ... as drawn by reset()
  Anchors a_;
  bool started_ = false;
  double last_gripper_ = 0;         // the gripper state at the last plan() call ...
  int64_t last_gripper_step_ = -1;  // ... and its control step (-1: none yet)
  // The last reachable joint solution, held if a tool target falls out of reach.
  mutable std::array<double, 5> last_joints_{};
};

}  // namespace fibertune::sim
