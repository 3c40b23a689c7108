// The embedded SO-101 pick-place benchmark: pick up a 2.5 cm block of a given colour and place
// it in the box. ref: paper Section 4.3 and Table 2 (contact / lift / task success per colour).
//
// Observations: a front and a wrist camera (RGB, 128x128 by default) and the 6-D joint state in
// LeRobot's SO-101 units; actions: absolute joint targets in the same units at 30 Hz over 2 ms
// physics steps. Block pose, box pose, lighting and front-camera pose are drawn from the
// episode seed, so (colour, seed) fixes the initial state; the same seed gives a bit-identical
// trajectory and images on the same machine (physics and the CPU rasteriser are
// deterministic; another CPU or Mesa version may differ in the last bits).
#pragma once

#include <mujoco/mujoco.h>

#include <memory>
#include <string>
#include <vector>

#include "eval/env.h"
#include "sim/gl_context.h"
#include "sim/scene.h"
#include "sim/stages.h"

namespace fibertune::sim {

class Renderer;

// Where the block and the box are drawn. kStandard puts the block right of the arm (y < 0) and
// the box left of it; kMirrored reflects both about the arm's vertical plane (y = 0); kNearBox
// keeps the block where kStandard draws it and moves the box 7 cm nearer the arm's base, so
// that a policy trained on kStandard reaches and grasps as before but must learn a new place.
enum class Layout { kStandard, kMirrored, kNearBox };

// Every layout, in the order of the enum.
inline constexpr Layout kAllLayouts[] = {Layout::kStandard, Layout::kMirrored, Layout::kNearBox};

// "standard" / "mirrored" / "near-box"; throws fibertune::Error naming the known layouts
// otherwise.
Layout parse_layout(const std::string& name);
const char* layout_name(Layout layout);

struct PickPlaceOptions {
  SceneOptions scene;
  std::vector<BlockColor> palette = default_palette();
  std::string color = "yellow";  // the block's colour (a palette name)
  Layout layout = Layout::kStandard;
  double control_hz = 30;
  double episode_seconds = 10;  // the episode limit
  GlBackend renderer = GlBackend::kOsMesa;
  bool render = true;  // render camera images into observations
  bool randomize_lighting = true;
  bool randomize_camera = true;
  // Control steps to keep running after success before done (recordings end on a settled
  // scene with the arm retreating; evaluation stops at once).
  int steps_after_success = 0;
  StageThresholds thresholds;
};

// Semantic classes of PickPlaceEnv::scene_classes, one per pixel: what a pretrained teacher's
// patch tokens should tell apart. Blocks (the task's and the distractors) take the class of
// their colour: kFirstColorClass + the colour's palette index.
enum SceneClass : uint8_t { kNothingClass = 0, kTableClass = 1, kArmClass = 2, kBoxClass = 3, kFirstColorClass = 4 };

class PickPlaceEnv : public eval::Env {
 public:
  // Builds the scene and (when rendering) the renderer. Throws fibertune::Error on bad options
  // or a renderer that cannot start.
  explicit PickPlaceEnv(PickPlaceOptions options = {});
  ~PickPlaceEnv() override;

  std::vector<std::string> conditions() const override;
  void set_condition(const std::string& condition) override;
  eval::Observation reset(uint64_t seed) override;
  eval::StepResult step(std::span<const float> action) override;
  int action_dim() const override { return kNumJoints; }
  double control_hz() const override { return options_.control_hz; }
  int64_t max_steps() const override { return max_steps_; }
  const eval::StageSteps& stage_steps() const override { return stage_steps_; }
  void set_render(bool render) override;
  std::vector<std::string> camera_names() const override { return {"front", "wrist"}; }

  // The measured stage inputs and detector output for the current state.
  StageInputs stage_inputs() const;
  StageState stages_now() const { return detect_stages(stage_inputs(), options_.thresholds); }
  // Actions clipped so far in this episode (components outside the joint limits).
  int64_t clipped_actions() const { return clipped_; }
  const BlockColor& color() const;
  std::string task() const;

  // Direct access for tests and tools (projecting points, constructing states).
  const mjModel* model() const { return model_; }
  mjData* data() { return data_; }
  // Recomputes derived quantities after a caller edited data()->qpos.
  void forward();
  // Renders camera `name` of the current state.
  eval::Image render(const std::string& camera);
  // The model geom id seen at each pixel of camera `name` (Renderer::segment), -1 for none.
  std::vector<int> segment(const std::string& camera);
  int cube_geom() const { return cube_geom_; }
  // The SceneClass at each pixel of camera `name` (row-major, width x height of the scene):
  // nothing, the table (and every world geom), the arm, the box, or a block's colour.
  std::vector<uint8_t> scene_classes(const std::string& camera);
  // kFirstColorClass + palette size.
  int num_scene_classes() const { return kFirstColorClass + static_cast<int>(options_.palette.size()); }
  const std::vector<BlockColor>& palette() const { return options_.palette; }
  // The current joint state in LeRobot units.
  std::vector<float> joint_state() const;

 private:
  void build_renderer();
  int camera_id(const std::string& camera) const;
  eval::Observation observe();
  void randomize(uint64_t seed);
  void physics_step(bool& contact_seen);

  PickPlaceOptions options_;
  mjModel* model_ = nullptr;
  mjData* data_ = nullptr;
  std::unique_ptr<Renderer> renderer_;
  int64_t max_steps_ = 0;
  int steps_per_second_ = 0;
  // Ids looked up once.
  int cube_body_ = -1, target_body_ = -1, cube_geom_ = -1, fixed_pad_ = -1, moving_pad_ = -1;
  int tcp_site_ = -1, front_cam_ = -1, wrist_cam_ = -1, cube_qpos_ = -1, cube_dof_ = -1;
  std::vector<int> joint_qpos_, distractor_body_, distractor_qpos_;
  std::vector<int> distractor_color_;  // palette index of each distractor's colour (-1: grey)
  // Episode state.
  int64_t step_ = 0;
  bool done_ = true;
  bool started_ = false;
  int64_t success_hold_ = 0;
  int64_t clipped_ = 0;
  eval::StageSteps stage_steps_;
  eval::StageFlags flags_;
};

// Joint angles (radians) <-> LeRobot SO-101 units (degrees; gripper 0..100 over its range).
float to_lerobot(int joint, double radians);
double from_lerobot(int joint, double value);

}  // namespace fibertune::sim
