#include "sim/kinematics.h"

#include <cmath>
#include <numbers>

#include "sim/scene.h"

namespace fibertune::sim {
namespace {

// Rotation about +y by t, in the arm's vertical plane (u forward, z up): clockwise.
std::array<double, 2> rot(const std::array<double, 2>& v, double t) {
  return {v[0] * std::cos(t) + v[1] * std::sin(t), -v[0] * std::sin(t) + v[1] * std::cos(t)};
}

double wrap_pi(double a) {
  while (a > std::numbers::pi) a -= 2 * std::numbers::pi;
  while (a < -std::numbers::pi) a += 2 * std::numbers::pi;
  return a;
}

}  // namespace

Vec3 tool_point(const std::array<double, 4>& q) {
  const auto e = rot(kUpperArm, q[1]);
  const auto w = rot(kForearm, q[1] + q[2]);
  const auto t = rot({kWristToRoll + kRollToTcp, 0}, q[1] + q[2] + q[3]);
  const double u = kLiftAxisX - kPanAxisX + e[0] + w[0] + t[0];
  const double z = kLiftAxisZ + e[1] + w[1] + t[1];
  return {kPanAxisX + u * std::cos(q[0]), u * std::sin(q[0]), z};
}

double roll_for_cube(double pan, double cube_yaw) {
  // The jaw opens along the roll frame's +y, which points at pan + pi/2 - roll when the
  // gripper points down (roll turns about the downward tool axis).
  double roll = pan + std::numbers::pi / 2 - cube_yaw;
  const double quarter = std::numbers::pi / 2;
  roll = roll - quarter * std::round(roll / quarter);
  return roll;
}

std::optional<std::array<double, 5>> top_down_ik(const Vec3& p, double yaw) {
  const double dx = p[0] - kPanAxisX, dy = p[1];
  const double pan = std::atan2(dy, dx);
  const double u = std::hypot(dx, dy);
  // The wrist-flex axis sits straight above the tool point.
  const double wu = u - (kLiftAxisX - kPanAxisX);
  const double wz = p[2] + kWristToRoll + kRollToTcp - kLiftAxisZ;
  const double l1 = std::hypot(kUpperArm[0], kUpperArm[1]);
  const double l2 = std::hypot(kForearm[0], kForearm[1]);
  const double a1 = std::atan2(kUpperArm[1], kUpperArm[0]);
  const double a2 = std::atan2(kForearm[1], kForearm[0]);
  const double d2 = wu * wu + wz * wz;
  const double c = (d2 - l1 * l1 - l2 * l2) / (2 * l1 * l2);
  if (c > 1 || c < -1) return std::nullopt;
  // Link angles (counter-clockwise from u): b1 upper arm, b2 = b1 - g forearm, elbow up.
  const double g = std::acos(c);
  const double b1 = std::atan2(wz, wu) + std::atan2(l2 * std::sin(g), l1 + l2 * std::cos(g));
  const double b2 = b1 - g;
  const double q1 = a1 - b1;
  const double q2 = (a2 - b2) - q1;
  const double q3 = std::numbers::pi / 2 - q1 - q2;
  const double roll = wrap_pi(pan + std::numbers::pi / 2 - yaw);
  std::array<double, 5> q = {pan, q1, q2, q3, roll};
  for (int j = 0; j < 5; ++j)
    if (q[j] < kJointLower[j] || q[j] > kJointUpper[j]) return std::nullopt;
  return q;
}

}  // namespace fibertune::sim
