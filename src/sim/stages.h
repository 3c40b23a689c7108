// Stage detection for pick-place, as a pure function of a few measured quantities so that it
// can be tested on constructed states. The environment measures them from MuJoCo's contacts
// and poses (pickplace_env.cpp).
#pragma once

#include <array>

namespace fibertune::sim {

struct StageInputs {
  bool fixed_pad_touch = false;   // the fixed jaw pad touches the cube
  bool moving_pad_touch = false;  // the moving jaw pad touches the cube
  std::array<double, 3> cube_pos{};
  double cube_bottom = 0;           // the cube's lowest point (z), metres
  double cube_speed = 0;            // linear speed, m/s
  std::array<double, 3> box_pos{};  // box origin (centre of the bottom of its floor)
  double table_z = 0;               // the table top
};

struct StageThresholds {
  double lift_height = 0.03;  // cube bottom above the table while held
  double rest_speed = 0.05;   // "resting" for success, m/s
};

struct StageState {
  bool contact = false;  // either pad touches the cube now
  bool held = false;     // both pads touch the cube now
  bool lifted = false;   // held with the cube bottom >= lift_height above the table
  bool in_box = false;   // cube centre inside the box walls, below their top
  bool success = false;  // in the box, resting, and touched by neither pad
};

StageState detect_stages(const StageInputs& in, const StageThresholds& t = {});

}  // namespace fibertune::sim
