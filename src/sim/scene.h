// The pick-place scene: an SO-101-style 5-DoF arm with a rotating jaw, a table, a 2.5 cm cube,
// an open target box and optional distractor cubes, written as MJCF for MuJoCo 2.2.2.
//
// Everything is a primitive geom (boxes, capsules, cylinders): the SO-101 meshes render ~15x
// slower on a CPU rasteriser and give one contact per pair in 2.2.2. The kinematic chain
// follows `so101_new_calib.xml` (TheRobotStudio SO-ARM100) at q = 0, with two simplifications
// recorded here: the 18 mm lateral offset of the lift/elbow/wrist axes and the 7 mm drop of the
// tool point below the wrist-roll axis are dropped, so the arm moves in one vertical plane
// through the pan axis and the analytic inverse kinematics (kinematics.h) is exact.
// ref: so101_libero_calvin.md section 1 (kinematics, limits), section 4 (2.2.2 grasp settings).
#pragma once

#include <array>
#include <string>
#include <vector>

namespace fibertune::sim {

inline constexpr int kNumJoints = 6;
inline constexpr std::array<const char*, kNumJoints> kJointNames = {"shoulder_pan", "shoulder_lift", "elbow_flex",
                                                                    "wrist_flex",   "wrist_roll",    "gripper"};
// Joint limits in radians (new calibration). ref: so101_new_calib.xml joint ranges.
inline constexpr std::array<double, kNumJoints> kJointLower = {-1.91986, -1.74533, -1.69, -1.65806, -2.74385, -0.17453};
inline constexpr std::array<double, kNumJoints> kJointUpper = {1.91986, 1.74533, 1.69, 1.65806, 2.84121, 1.74533};

// Geometry of the chain at q = 0 (metres, base frame; z up, x forward).
inline constexpr double kPanAxisX = 0.039, kPanAxisZ = 0.062;
inline constexpr double kLiftAxisX = 0.069, kLiftAxisZ = 0.117;
inline constexpr std::array<double, 2> kUpperArm = {0.028, 0.112};  // lift -> elbow (x, z)
inline constexpr std::array<double, 2> kForearm = {0.135, 0.005};   // elbow -> wrist_flex
inline constexpr double kWristToRoll = 0.061;                       // wrist_flex -> roll frame
inline constexpr double kRollToTcp = 0.098;                         // roll frame -> pinch point

// The cube and the target box.
inline constexpr double kCubeHalf = 0.0125;      // a 2.5 cm cube
inline constexpr double kBoxInnerHalf = 0.04;    // 8 x 8 cm inside
inline constexpr double kBoxWallHeight = 0.025;  // above the box floor
inline constexpr double kBoxWallThickness = 0.005;
inline constexpr double kBoxFloorThickness = 0.004;

struct Rgb {
  float r = 0, g = 0, b = 0;
};

// A named block colour. The paper's in-distribution colours are yellow, orange and purple;
// green is held out.
struct BlockColor {
  std::string name;
  Rgb rgb;
  bool held_out = false;
};

// The default palette: the paper's yellow, orange, purple (in distribution) and green (held
// out), then red, blue, cyan and pink, so that a source mixture and a pretrained teacher can
// see eight hues. Distractors take the palette's colours that are not held out.
std::vector<BlockColor> default_palette();

// Looks `name` up in `palette`; throws fibertune::Error listing the known names otherwise.
const BlockColor& find_color(const std::vector<BlockColor>& palette, const std::string& name);

// Parses "name=r,g,b[,heldout];..." (components in [0, 1]) into a palette, for user-defined
// colours. Throws fibertune::Error naming the entry that is malformed.
std::vector<BlockColor> parse_palette(const std::string& text);

struct SceneOptions {
  int image_width = 128;  // both cameras
  int image_height = 128;
  int num_distractors = 0;  // extra cubes in other palette colours
  // Multisample anti-aliasing of the offscreen buffer (MuJoCo's offsamples); 0 is fastest.
  int offsamples = 0;
  double timestep = 0.002;  // physics step, seconds
};

// The MJCF text of the scene. Cube, distractor and box poses, colours, lights and camera
// poses are placeholders that PickPlaceEnv::reset sets from the episode seed. Throws
// fibertune::Error on out-of-range options (image size, distractor count).
std::string build_mjcf(const SceneOptions& options);

}  // namespace fibertune::sim
