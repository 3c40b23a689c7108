// Closed-form kinematics of the scene's arm (scene.h): the tool point (the pinch point between
// the jaw pads) for given joint angles, and the joint angles that put the tool point at a
// position with the gripper pointing straight down. Angles in radians, positions in metres in
// the base frame.
#pragma once

#include <array>
#include <optional>

namespace fibertune::sim {

using Vec3 = std::array<double, 3>;

// The tool point for joint angles q = (pan, lift, elbow, wrist_flex) (roll and jaw do not move
// it: the tool point lies on the roll axis).
Vec3 tool_point(const std::array<double, 4>& q);

// Joints (pan, lift, elbow, wrist_flex, wrist_roll) that put the tool point at `p` with the
// gripper pointing down and the jaw opening along the horizontal direction `yaw` (radians,
// from +x; equivalent modulo pi/2 for a cube, pick `yaw` accordingly). Elbow-up branch.
// nullopt when `p` is out of reach or a joint would leave its range.
std::optional<std::array<double, 5>> top_down_ik(const Vec3& p, double yaw);

// The wrist roll that makes the jaw open along a face normal of a cube with yaw `cube_yaw`
// when the arm's pan is `pan`, chosen in [-pi/4, pi/4]; and the matching opening direction.
double roll_for_cube(double pan, double cube_yaw);

}  // namespace fibertune::sim
