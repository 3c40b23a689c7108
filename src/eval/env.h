// The Env seam (DESIGN.md): what an evaluation runner or a recorder drives, defined here by
// the evaluation side that drives it. The embedded pick-place simulator (sim/) implements it
// in-process; a remote client can implement it over the serve protocol. Header-only and free
// of MuJoCo, so runners build without the simulator.
#pragma once

#include <array>
#include <cstdint>
#include <map>
#include <span>
#include <string>
#include <vector>

namespace fibertune::eval {

// An RGB image, HWC, rows top to bottom.
struct Image {
  int width = 0;
  int height = 0;
  std::vector<uint8_t> rgb;  // [height, width, 3]
};

// Simulator ground truth, for scripted policies and diagnostics only (a learned policy sees
// the cameras and the joint state). Positions in metres, world frame.
struct PrivilegedState {
  std::array<double, 3> cube_pos{};
  std::array<double, 4> cube_quat{1, 0, 0, 0};  // w, x, y, z
  std::array<double, 3> target_pos{};           // centre of the box floor's top
  std::array<double, 3> tool_pos{};             // the pinch point between the jaw pads
};

struct Observation {
  int64_t step = 0;  // control steps since reset
  double time = 0;   // seconds since reset
  std::string task;  // e.g. "pick up the yellow block and place it in the box"
  // Joint state in LeRobot's SO-101 units: shoulder_pan .. wrist_roll in degrees, gripper
  // 0 (closed) .. 100 (open).
  std::vector<float> state;
  std::map<std::string, Image> images;  // by camera name ("front", "wrist"); empty if not rendered
  PrivilegedState privileged;
};

// Progress through the task's stages after a step (each stays true once reached).
struct StageFlags {
  bool contact = false;  // a jaw pad has touched the cube
  bool lift = false;     // the cube has been held >= 3 cm above the table
  bool success = false;  // the cube rests in the box, released
};

// The first control step (0-based index of the action) at which each stage was reached; -1 if
// it was not.
struct StageSteps {
  int64_t contact = -1;
  int64_t lift = -1;
  int64_t success = -1;
};

struct StepResult {
  Observation observation;
  StageFlags stages;
  bool done = false;
  // Why the episode ended without success ("time limit", "non-finite action ..."); empty on
  // success or while running.
  std::string failure;
};

class Env {
 public:
  virtual ~Env() = default;
  // Named conditions of the task (block colours), and the one used by the next reset().
  virtual std::vector<std::string> conditions() const = 0;
  virtual void set_condition(const std::string& condition) = 0;
  // Starts an episode whose initial state is a pure function of (condition, seed).
  virtual Observation reset(uint64_t seed) = 0;
  // Applies one action (absolute joint targets, the state's units) for one control period.
  // Out-of-range components are clipped; a non-finite one ends the episode as a failure.
  // Throws fibertune::Error only on misuse (wrong action size, stepping a finished episode).
  virtual StepResult step(std::span<const float> action) = 0;
  virtual int action_dim() const = 0;
  virtual double control_hz() const = 0;
  virtual int64_t max_steps() const = 0;
  virtual const StageSteps& stage_steps() const = 0;
  // Whether observations carry camera images (a scripted policy needs none; turning them off
  // makes its episodes much cheaper).
  virtual void set_render(bool render) = 0;
  virtual std::vector<std::string> camera_names() const = 0;
};

}  // namespace fibertune::eval
