#include "sim/stages.h"

#include <cmath>

#include "sim/scene.h"

namespace fibertune::sim {

StageState detect_stages(const StageInputs& in, const StageThresholds& t) {
  StageState s;
  s.contact = in.fixed_pad_touch || in.moving_pad_touch;
  s.held = in.fixed_pad_touch && in.moving_pad_touch;
  s.lifted = s.held && in.cube_bottom - in.table_z >= t.lift_height;
  // Inside the walls: the centre within the inner square (the cube cannot be both inside and
  // straddling a wall with its centre there, the walls being thinner than half a cube) and
  // below the rim.
  const double dx = in.cube_pos[0] - in.box_pos[0], dy = in.cube_pos[1] - in.box_pos[1];
  s.in_box = std::abs(dx) < kBoxInnerHalf && std::abs(dy) < kBoxInnerHalf &&
             in.cube_pos[2] < in.box_pos[2] + kBoxFloorThickness + kBoxWallHeight;
  s.success = s.in_box && !s.contact && in.cube_speed < t.rest_speed;
  return s;
}

}  // namespace fibertune::sim
