#include "sim/scene.h"

#include <cmath>
#include <sstream>

#include <fmt/format.h>

#include "core/error.h"

namespace fibertune::sim {
namespace {

// The jaw closes on a 2.5 cm cube at about this angle (ref: so101_libero_calvin.md section 1:
// "pinched at about 0.1-0.2 rad"); its pad is tilted so that it lies flat on the cube there.
constexpr double kPinchAngle = 0.14;
constexpr double kHingeX = 0.045, kHingeY = 0.012;  // moving-jaw hinge in the roll frame
constexpr double kPadHalf[3] = {0.0125, 0.003, 0.01};
constexpr double kFixedPadInner = -0.014;  // fixed jaw inner face (1.5 mm clearance)

std::string num(double v) { return fmt::format("{:.6g}", v); }

template <typename... T>
std::string vec(T... v) {
  std::string out;
  const auto add = [&out](double value) {
    if (!out.empty()) out.push_back(' ');
    out.append(num(value));
  };
  (add(static_cast<double>(v)), ...);
  return out;
}

}  // namespace

std::vector<BlockColor> default_palette() {
  return {
      {"yellow", {0.95f, 0.80f, 0.10f}, false}, {"orange", {0.95f, 0.45f, 0.08f}, false},
      {"purple", {0.50f, 0.20f, 0.70f}, false}, {"green", {0.15f, 0.70f, 0.25f}, true},
      {"red", {0.85f, 0.12f, 0.10f}, false},    {"blue", {0.12f, 0.25f, 0.85f}, false},
      {"cyan", {0.10f, 0.70f, 0.80f}, false},   {"pink", {0.95f, 0.35f, 0.65f}, false},
  };
}

const BlockColor& find_color(const std::vector<BlockColor>& palette, const std::string& name) {
  std::string known;
  for (const auto& c : palette) {
    if (c.name == name) return c;
    known += (known.empty() ? "" : ", ") + c.name;
  }
  fail("unknown block colour '", name, "' (palette: ", known, ")");
}

std::vector<BlockColor> parse_palette(const std::string& text) {
  std::vector<BlockColor> out;
  std::stringstream entries(text);
  std::string entry;
  while (std::getline(entries, entry, ';')) {
    if (entry.empty()) continue;
    const auto eq = entry.find('=');
    check(eq != std::string::npos && eq > 0, "palette entry '", entry, "': expected name=r,g,b[,heldout]");
    BlockColor c;
    c.name = entry.substr(0, eq);
    std::stringstream parts(entry.substr(eq + 1));
    std::string part;
    std::vector<std::string> fields;
    while (std::getline(parts, part, ',')) fields.push_back(part);
    check(fields.size() == 3 || (fields.size() == 4 && fields[3] == "heldout"), "palette entry '", entry,
          "': expected name=r,g,b[,heldout]");
    float rgb[3];
    for (int i = 0; i < 3; ++i) {
      char* end = nullptr;
      rgb[i] = std::strtof(fields[i].c_str(), &end);
      check(end != fields[i].c_str() && *end == '\0' && rgb[i] >= 0 && rgb[i] <= 1, "palette entry '", entry,
            "': colour components must be numbers in [0, 1]");
    }
    c.rgb = {rgb[0], rgb[1], rgb[2]};
    c.held_out = fields.size() == 4;
    for (const auto& other : out) check(other.name != c.name, "palette: colour '", c.name, "' is given twice");
    out.push_back(c);
  }
  check(!out.empty(), "palette '", text, "' names no colour");
  return out;
}

namespace {

// <option>, <visual>, <asset> and <default>: the physics and rendering settings and the classes
// the bodies below use.
void write_settings(std::ostream& x, const SceneOptions& o) {
  x << R"(<mujoco model="so101_pickplace">
  <compiler angle="radian" autolimits="true"/>
  <!-- ref: so101_libero_calvin.md section 4: Euler at 2 ms, elliptic cone, impratio 10,
       a few noslip iterations against slip in the grasp. -->
  <option timestep=")"
    << num(o.timestep) << R"(" integrator="Euler" cone="elliptic" impratio="10"
          noslip_iterations="2" iterations="50" tolerance="1e-10"/>
  <size njmax="400" nconmax="120"/>
  <visual>
    <global offwidth=")"
    << o.image_width << R"(" offheight=")" << o.image_height << R"(" fovy="45"/>
    <quality offsamples=")"
    << o.offsamples << R"(" shadowsize="0"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.45 0.45 0.45" specular="0 0 0"/>
    <map znear="0.01" zfar="20"/>
  </visual>
  <asset>
    <material name="matte" specular="0" shininess="0" reflectance="0"/>
  </asset>
  <default>
    <!-- Visual-only geoms by default; collision geoms say so. Bits: world objects are
         contype 1 / conaffinity 3, gripper parts contype 2 / conaffinity 1, so the gripper
         touches the world but never itself. -->
    <geom contype="0" conaffinity="0" material="matte" rgba="0.92 0.92 0.9 1"/>
    <!-- STS3215-like servo (ref: so101_new_calib.xml class sts3215: armature 0.028,
         frictionloss 0.052). 2.2.2 has no actuator kv, so joint damping stands in for the
         servo's derivative term (so101_libero_calvin.md section 4). Damping also resists
         steady motion and caps the speed at forcerange / damping; the real +-3.35 N m would
         cap it at ~45 deg/s, far below the servo's ~270 deg/s no-load speed, so the force
         range is raised to +-10 N m (a ~140 deg/s cap). -->
    <joint damping="4" armature="0.03" frictionloss="0.052"/>
    <position kp="300" forcerange="-10 10"/>
    <default class="world">
      <geom contype="1" conaffinity="3" friction="1 0.005 0.0001" condim="4" solref="0.005 1"/>
    </default>
    <default class="grip">
      <geom contype="2" conaffinity="1" friction="1 0.005 0.0001" condim="4" solref="0.005 1"
            rgba="0.15 0.15 0.16 1"/>
    </default>
  </default>
)";
}

// The table, the front camera and the SO-101-like arm with its wrist camera and gripper.
void write_arm(std::ostream& x) {
  // Moving-jaw pad: its centre sits on the cube face (y = half + pad half thickness) at the
  // pinch angle; expressed in the jaw frame by rotating back by that angle.
  const double px = 0.098 - kHingeX, py = kCubeHalf + kPadHalf[1] - kHingeY;
  const double c = std::cos(-kPinchAngle), s = std::sin(-kPinchAngle);
  const double pad_x = c * px - s * py, pad_y = s * px + c * py;

  x << R"(    <light name="key" directional="true" castshadow="false" pos="0 0 1.5" dir="0 0 -1"
           diffuse="0.5 0.5 0.5" specular="0 0 0"/>
    <geom name="table" class="world" type="box" pos="0.15 0 -0.02" size="0.45 0.45 0.02"
          rgba="0.62 0.62 0.64 1"/>
    <camera name="front" pos="0.65 0 0.42" xyaxes="0 1 0 -0.5 0 1" fovy="45"/>
    <body name="base" pos="0 0 0">
      <geom type="cylinder" pos=")"
    << vec(kPanAxisX, 0, 0.031) << R"(" size="0.042 0.031" rgba="0.2 0.2 0.22 1"/>
      <body name="shoulder" pos=")"
    << vec(kPanAxisX, 0, kPanAxisZ) << R"(">
        <inertial pos="0.015 0 0.03" mass="0.10" diaginertia="1e-4 1e-4 1e-4"/>
        <joint name="shoulder_pan" axis="0 0 1" range=")"
    << vec(kJointLower[0], kJointUpper[0]) << R"("/>
        <geom type="box" pos="0.015 0 0.025" size="0.03 0.028 0.03"/>
        <body name="upper_arm" pos=")"
    << vec(kLiftAxisX - kPanAxisX, 0, kLiftAxisZ - kPanAxisZ) << R"(">
          <inertial pos=")"
    << vec(kUpperArm[0] / 2, 0, kUpperArm[1] / 2) << R"(" mass="0.10" diaginertia="2e-4 2e-4 5e-5"/>
          <joint name="shoulder_lift" axis="0 1 0" range=")"
    << vec(kJointLower[1], kJointUpper[1]) << R"("/>
          <geom type="capsule" fromto=")"
    << vec(0, 0, 0, kUpperArm[0], 0, kUpperArm[1]) << R"(" size="0.018"/>
          <body name="lower_arm" pos=")"
    << vec(kUpperArm[0], 0, kUpperArm[1]) << R"(">
            <inertial pos=")"
    << vec(kForearm[0] / 2, 0, kForearm[1] / 2) << R"(" mass="0.10" diaginertia="5e-5 2e-4 2e-4"/>
            <joint name="elbow_flex" axis="0 1 0" range=")"
    << vec(kJointLower[2], kJointUpper[2]) << R"("/>
            <geom type="capsule" fromto=")"
    << vec(0, 0, 0, kForearm[0], 0, kForearm[1]) << R"(" size="0.016"/>
            <body name="wrist" pos=")"
    << vec(kForearm[0], 0, kForearm[1]) << R"(">
              <inertial pos="0.03 0 0" mass="0.05" diaginertia="2e-5 3e-5 3e-5"/>
              <joint name="wrist_flex" axis="0 1 0" range=")"
    << vec(kJointLower[3], kJointUpper[3]) << R"("/>
              <geom type="box" pos=")"
    << vec(kWristToRoll / 2, 0, 0) << R"(" size=")" << vec(kWristToRoll / 2, 0.02, 0.016) << R"("/>
              <body name="gripper_body" pos=")"
    << vec(kWristToRoll, 0, 0) << R"(">
                <inertial pos="0.04 -0.005 0" mass="0.08" diaginertia="3e-5 5e-5 5e-5"/>
                <joint name="wrist_roll" axis="1 0 0" range=")"
    << vec(kJointLower[4], kJointUpper[4]) << R"("/>
                <geom name="palm" class="grip" type="box" pos="0.025 0 0" size="0.022 0.024 0.018" rgba="0.92 0.92 0.9 1"/>
                <geom name="fixed_pad" class="grip" type="box" pos=")"
    << vec(0.08025, kFixedPadInner - kPadHalf[1], 0) << R"(" size=")" << vec(0.03025, kPadHalf[1], kPadHalf[2])
    << R"("/>
                <site name="tcp" pos=")"
    << vec(kRollToTcp, 0, 0) << R"(" size="0.002"/>
                <camera name="wrist" pos="0.03 0 0.045" xyaxes="0 -1 0 0.41 0 0.912" fovy="70"/>
                <body name="moving_jaw" pos=")"
    << vec(kHingeX, kHingeY, 0) << R"(">
                  <inertial pos="0.03 0.005 0" mass="0.02" diaginertia="5e-6 1e-5 1e-5"/>
                  <joint name="gripper" axis="0 0 1" range=")"
    << vec(kJointLower[5], kJointUpper[5]) << R"(" damping="0.1" armature="0.002" frictionloss="0.002"/>
                  <geom type="capsule" fromto=")"
    << vec(0, 0.004, 0, pad_x * 0.8, pad_y + 0.002, 0) << R"(" size="0.005" rgba="0.92 0.92 0.9 1"/>
                  <geom name="moving_pad" class="grip" type="box" pos=")"
    << vec(pad_x, pad_y, 0) << R"(" euler=")" << vec(0, 0, -kPinchAngle) << R"(" size=")"
    << vec(kPadHalf[0], kPadHalf[1], kPadHalf[2]) << R"("/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
)";
}

// The block, the distractors (parked off the table until randomize() places them) and the box.
void write_objects(std::ostream& x, const SceneOptions& o) {
  x << R"(    <body name="cube" pos="0.2 -0.08 )" << num(kCubeHalf) << R"(">
      <freejoint name="cube"/>
      <geom name="cube" class="world" type="box" size=")"
    << vec(kCubeHalf, kCubeHalf, kCubeHalf) << R"(" mass="0.03" rgba="0.95 0.8 0.1 1"/>
    </body>
)";
  for (int i = 0; i < o.num_distractors; ++i) {
    x << "    <body name=\"distractor" << i << "\" pos=\"" << vec(-0.3 - 0.1 * i, 0.3, kCubeHalf)
      << "\">\n      <freejoint/>\n      <geom name=\"distractor" << i << "\" class=\"world\" type=\"box\" size=\""
      << vec(kCubeHalf, kCubeHalf, kCubeHalf) << "\" mass=\"0.03\" rgba=\"0.5 0.5 0.5 1\"/>\n    </body>\n";
  }
  const double wall_z = kBoxFloorThickness + kBoxWallHeight / 2;
  const double wall_c = kBoxInnerHalf + kBoxWallThickness / 2;
  const double wall_len = kBoxInnerHalf + kBoxWallThickness;
  const char* box_rgba = "0.30 0.26 0.24 1";
  x << "    <body name=\"target\" pos=\"0.2 0.1 0\">\n"
    << "      <geom name=\"box_floor\" class=\"world\" type=\"box\" pos=\"" << vec(0, 0, kBoxFloorThickness / 2)
    << "\" size=\"" << vec(wall_len, wall_len, kBoxFloorThickness / 2) << "\" rgba=\"" << box_rgba << "\"/>\n";
  const double walls[4][2] = {{wall_c, 0}, {-wall_c, 0}, {0, wall_c}, {0, -wall_c}};
  for (int i = 0; i < 4; ++i) {
    const bool along_y = walls[i][0] != 0;
    x << "      <geom class=\"world\" type=\"box\" pos=\"" << vec(walls[i][0], walls[i][1], wall_z) << "\" size=\""
      << (along_y ? vec(kBoxWallThickness / 2, wall_len, kBoxWallHeight / 2)
                  : vec(wall_len, kBoxWallThickness / 2, kBoxWallHeight / 2))
      << "\" rgba=\"" << box_rgba << "\"/>\n";
  }
  x << "    </body>\n";
}

void write_actuators(std::ostream& x) {
  x << "  <actuator>\n";
  for (int j = 0; j < kNumJoints - 1; ++j) {
    x << "    <position name=\"" << kJointNames[j] << "\" joint=\"" << kJointNames[j] << "\" ctrlrange=\""
      << vec(kJointLower[j], kJointUpper[j]) << "\"/>\n";
  }
  // The jaw: a soft servo so the clamp force stays a few newtons (the real +-3 N m would press
  // ~35 N at the tip and sink deep into the soft contact). ref: so101_libero_calvin.md s. 4.
  x << "    <position name=\"gripper\" joint=\"gripper\" kp=\"1\" forcerange=\"-0.3 0.3\" ctrlrange=\""
    << vec(kJointLower[5], kJointUpper[5]) << "\"/>\n";
  x << "  </actuator>\n</mujoco>\n";
}

void check_scene_options(const SceneOptions& o) {
  check(o.image_width >= 16 && o.image_width <= 4096 && o.image_height >= 16 && o.image_height <= 4096,
        "sim image size ", o.image_width, "x", o.image_height, ": expected 16..4096 pixels a side");
  check(o.num_distractors >= 0 && o.num_distractors <= 4, "sim distractors ", o.num_distractors, ": expected 0..4");
  check(o.offsamples >= 0 && o.offsamples <= 16, "sim offsamples ", o.offsamples, ": expected 0..16");
  check(o.timestep > 0 && o.timestep <= 0.005, "sim timestep ", o.timestep, ": expected (0, 0.005] seconds");
}

}  // namespace

std::string build_mjcf(const SceneOptions& o) {
  check_scene_options(o);
  std::ostringstream x;
  write_settings(x, o);
  x << "  <worldbody>\n";
  write_arm(x);
  write_objects(x, o);
  x << "  </worldbody>\n";
  write_actuators(x);
  return x.str();
}

}  // namespace fibertune::sim
