#include "sim/pickplace_env.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <memory>
#include <numbers>

#include "core/error.h"
#include "sim/kinematics.h"
#include "sim/mujoco_errors.h"
#include "sim/renderer.h"
#include "sim/rng.h"

namespace fibertune::sim {
namespace {

// Where blocks and the box are drawn (metres, base frame). The regions keep every grasp and
// release point inside the arm's top-down reach (tested in sim tests).
// With the gripper pointing down the long wrist (0.16 m from the flex axis to the pinch point)
// limits the reach: about 7.5 cm above the table at 0.22 m from the pan axis, 6 cm at 0.24 m.
constexpr double kCubeX[2] = {0.15, 0.23}, kCubeY[2] = {-0.12, -0.03};
constexpr double kBoxX[2] = {0.15, 0.22}, kBoxY[2] = {0.07, 0.13};
constexpr double kNearBoxX[2] = {0.10, 0.13}, kNearBoxY[2] = {0.05, 0.08};  // Layout::kNearBox
// The block's yaw is drawn relative to the direction it is seen from the arm: at 64 pixels a
// 2.5 cm cube spans a few, so its yaw is barely visible, and over the full +-45 degrees the jaw
// roll that fits it jumps by 90 degrees where two faces tie.
constexpr double kCubeYawSpread = 25 * std::numbers::pi / 180;
constexpr double kDistractorX[2] = {0.11, 0.26}, kDistractorY[2] = {-0.2, 0.2};
// The arm's home: tool point above the table centre, jaw half open.
constexpr Vec3 kHomeTool = {0.18, 0.0, 0.075};
constexpr double kHomeGripper = 0.3;
// Settling before t = 0 so that every episode starts from rest.
constexpr int kSettleSteps = 50;

int id_of(const mjModel* m, mjtObj type, const char* name) {
  const int id = mj_name2id(m, type, name);
  check(id >= 0, "pick-place scene: no ", name);
  return id;
}

bool touching(const mjData* d, int geom_a, int geom_b) {
  for (int i = 0; i < d->ncon; ++i) {
    const auto& c = d->contact[i];
    if ((c.geom1 == geom_a && c.geom2 == geom_b) || (c.geom1 == geom_b && c.geom2 == geom_a)) return true;
  }
  return false;
}

void look_at(mjModel* m, int cam, const std::array<double, 3>& pos, const std::array<double, 3>& target) {
  // Camera axes: -z looks at the target, x is horizontal, y completes a right-handed frame.
  mjtNum look[3] = {target[0] - pos[0], target[1] - pos[1], target[2] - pos[2]};
  mju_normalize3(look);
  const mjtNum up[3] = {0, 0, 1};
  mjtNum x[3], y[3], z[3] = {-look[0], -look[1], -look[2]};
  mju_cross(x, look, up);
  mju_normalize3(x);
  mju_cross(y, z, x);
  const mjtNum mat[9] = {x[0], y[0], z[0], x[1], y[1], z[1], x[2], y[2], z[2]};
  mju_mat2Quat(m->cam_quat + 4 * cam, mat);
  for (int i = 0; i < 3; ++i) m->cam_pos[3 * cam + i] = pos[i];
}

}  // namespace

Layout parse_layout(const std::string& name) {
  for (const Layout layout : kAllLayouts)
    if (name == layout_name(layout)) return layout;
  fail("unknown layout '", name, "' (known: standard, mirrored, near-box)");
}

const char* layout_name(Layout layout) {
  switch (layout) {
    case Layout::kStandard: return "standard";
    case Layout::kMirrored: return "mirrored";
    case Layout::kNearBox: return "near-box";
  }
  return "?";
}

float to_lerobot(int joint, double radians) {
  if (joint == kNumJoints - 1)
    return static_cast<float>((radians - kJointLower[joint]) / (kJointUpper[joint] - kJointLower[joint]) * 100.0);
  return static_cast<float>(radians * 180.0 / std::numbers::pi);
}

double from_lerobot(int joint, double value) {
  if (joint == kNumJoints - 1) return kJointLower[joint] + value / 100.0 * (kJointUpper[joint] - kJointLower[joint]);
  return value * std::numbers::pi / 180.0;
}

PickPlaceEnv::PickPlaceEnv(PickPlaceOptions options) : options_(std::move(options)) {
  install_mujoco_error_handler();
  check(options_.control_hz > 0 && options_.control_hz <= 200, "sim control_hz ", options_.control_hz,
        ": expected (0, 200]");
  check(options_.episode_seconds > 0 && options_.episode_seconds <= 600, "sim episode_seconds ",
        options_.episode_seconds, ": expected (0, 600]");
  check(options_.steps_after_success >= 0, "sim steps_after_success must be >= 0");
  const double sps = 1.0 / options_.scene.timestep;
  check(std::abs(sps - std::round(sps)) < 1e-6, "sim timestep ", options_.scene.timestep,
        ": 1/timestep must be a whole number of steps per second");
  steps_per_second_ = static_cast<int>(std::round(sps));
  check(steps_per_second_ >= options_.control_hz, "sim: control_hz ", options_.control_hz, " exceeds the physics rate");
  find_color(options_.palette, options_.color);
  max_steps_ = static_cast<int64_t>(std::llround(options_.episode_seconds * options_.control_hz));

  const std::string xml = build_mjcf(options_.scene);
  // MuJoCo 2.2.2 has no string loader: it reads from its virtual file system.
  // (mjVFS holds a 2 MB name table: keep it off the stack.)
  auto vfs = std::make_unique<mjVFS>();
  mj_defaultVFS(vfs.get());
  check(mj_makeEmptyFileVFS(vfs.get(), "pickplace.xml", static_cast<int>(xml.size())) == 0,
        "pick-place scene: cannot allocate the model text");
  const int file = mj_findFileVFS(vfs.get(), "pickplace.xml");
  std::memcpy(vfs->filedata[file], xml.data(), xml.size());
  char error[1000] = "";
  model_ = mj_loadXML("pickplace.xml", vfs.get(), error, sizeof error);
  mj_deleteVFS(vfs.get());
  check(model_ != nullptr, "pick-place scene: MuJoCo rejected the model: ", error);
  data_ = mj_makeData(model_);

  cube_body_ = id_of(model_, mjOBJ_BODY, "cube");
  target_body_ = id_of(model_, mjOBJ_BODY, "target");
  cube_geom_ = id_of(model_, mjOBJ_GEOM, "cube");
  fixed_pad_ = id_of(model_, mjOBJ_GEOM, "fixed_pad");
  moving_pad_ = id_of(model_, mjOBJ_GEOM, "moving_pad");
  tcp_site_ = id_of(model_, mjOBJ_SITE, "tcp");
  front_cam_ = id_of(model_, mjOBJ_CAMERA, "front");
  wrist_cam_ = id_of(model_, mjOBJ_CAMERA, "wrist");
  const int cube_joint = id_of(model_, mjOBJ_JOINT, "cube");
  cube_qpos_ = model_->jnt_qposadr[cube_joint];
  cube_dof_ = model_->jnt_dofadr[cube_joint];
  for (const char* name : kJointNames) joint_qpos_.push_back(model_->jnt_qposadr[id_of(model_, mjOBJ_JOINT, name)]);
  for (int i = 0; i < options_.scene.num_distractors; ++i) {
    const std::string name = "distractor" + std::to_string(i);
    const int body = id_of(model_, mjOBJ_BODY, name.c_str());
    distractor_body_.push_back(body);
    distractor_qpos_.push_back(model_->jnt_qposadr[model_->body_jntadr[body]]);
  }
  if (options_.render) build_renderer();
}

PickPlaceEnv::~PickPlaceEnv() {
  renderer_.reset();
  if (data_) mj_deleteData(data_);
  if (model_) mj_deleteModel(model_);
}

void PickPlaceEnv::build_renderer() {
  renderer_ =
      std::make_unique<Renderer>(model_, options_.renderer, options_.scene.image_width, options_.scene.image_height);
}

void PickPlaceEnv::set_render(bool render) {
  options_.render = render;
  if (render && !renderer_) build_renderer();
}

std::vector<std::string> PickPlaceEnv::conditions() const {
  std::vector<std::string> out;
  for (const auto& c : options_.palette) out.push_back(c.name);
  return out;
}

void PickPlaceEnv::set_condition(const std::string& condition) {
  find_color(options_.palette, condition);
  options_.color = condition;
}

const BlockColor& PickPlaceEnv::color() const { return find_color(options_.palette, options_.color); }

std::string PickPlaceEnv::task() const { return "pick up the " + options_.color + " block and place it in the box"; }

void PickPlaceEnv::randomize(uint64_t seed) {
  // One stream per quantity, so adding a randomised quantity later does not move the others.
  Rng layout(derive_seed(seed, 1, 0)), look(derive_seed(seed, 2, 0)), arm(derive_seed(seed, 3, 0));

  // The mirrored layout reflects the same draws, so a seed gives mirror-image episodes.
  const double side = options_.layout == Layout::kMirrored ? -1.0 : 1.0;
  const bool near_box = options_.layout == Layout::kNearBox;
  const double* box_xs = near_box ? kNearBoxX : kBoxX;
  const double* box_ys = near_box ? kNearBoxY : kBoxY;
  const double cube_x = layout.uniform(kCubeX[0], kCubeX[1]);
  const double cube_y = side * layout.uniform(kCubeY[0], kCubeY[1]);
  const double yaw = std::atan2(cube_y, cube_x - kPanAxisX) + side * layout.uniform(-kCubeYawSpread, kCubeYawSpread);
  const double box_x = layout.uniform(box_xs[0], box_xs[1]);
  const double box_y = side * layout.uniform(box_ys[0], box_ys[1]);
  model_->body_pos[3 * target_body_ + 0] = box_x;
  model_->body_pos[3 * target_body_ + 1] = box_y;

  mjtNum* q = data_->qpos + cube_qpos_;
  q[0] = cube_x;
  q[1] = cube_y;
  q[2] = kCubeHalf;
  q[3] = std::cos(yaw / 2);
  q[4] = 0;
  q[5] = 0;
  q[6] = std::sin(yaw / 2);

  const BlockColor& block = color();
  float* rgba = model_->geom_rgba + 4 * cube_geom_;
  rgba[0] = block.rgb.r;
  rgba[1] = block.rgb.g;
  rgba[2] = block.rgb.b;
  rgba[3] = 1;

  // Distractors: other in-distribution colours, away from the block, the box and each other.
  std::vector<int> others;  // palette indices
  for (size_t k = 0; k < options_.palette.size(); ++k) {
    const auto& c = options_.palette[k];
    if (c.name != block.name && !c.held_out) others.push_back(static_cast<int>(k));
  }
  distractor_color_.assign(distractor_body_.size(), -1);
  std::vector<std::array<double, 2>> placed = {{cube_x, cube_y}};
  for (size_t i = 0; i < distractor_body_.size(); ++i) {
    double x = 0, y = 0;
    for (int attempt = 0; attempt < 1000; ++attempt) {
      x = layout.uniform(kDistractorX[0], kDistractorX[1]);
      y = side * layout.uniform(kDistractorY[0], kDistractorY[1]);
      bool ok = std::max(std::abs(x - box_x), std::abs(y - box_y)) > kBoxInnerHalf + 0.035;
      for (const auto& p : placed) ok = ok && std::hypot(x - p[0], y - p[1]) > 0.07;
      if (ok) break;
    }
    placed.push_back({x, y});
    mjtNum* dq = data_->qpos + distractor_qpos_[i];
    const double dyaw = side * layout.uniform(-std::numbers::pi / 4, std::numbers::pi / 4);
    dq[0] = x;
    dq[1] = y;
    dq[2] = kCubeHalf;
    dq[3] = std::cos(dyaw / 2);
    dq[4] = dq[5] = 0;
    dq[6] = std::sin(dyaw / 2);
    const int geom = model_->body_geomadr[distractor_body_[i]];
    if (!others.empty()) distractor_color_[i] = others[static_cast<size_t>(layout.next() % others.size())];
    const Rgb c = distractor_color_[i] < 0 ? Rgb{0.5f, 0.5f, 0.5f}
                                           : options_.palette[static_cast<size_t>(distractor_color_[i])].rgb;
    model_->geom_rgba[4 * geom + 0] = c.r;
    model_->geom_rgba[4 * geom + 1] = c.g;
    model_->geom_rgba[4 * geom + 2] = c.b;
  }

  // Lighting: the key light's direction and strength, and the ambient level.
  const double lx = options_.randomize_lighting ? look.uniform(-0.35, 0.35) : 0.0;
  const double ly = options_.randomize_lighting ? look.uniform(-0.35, 0.35) : 0.0;
  const double diffuse = options_.randomize_lighting ? look.uniform(0.4, 0.6) : 0.5;
  const double ambient = options_.randomize_lighting ? look.uniform(0.3, 0.4) : 0.35;
  mjtNum dir[3] = {lx, ly, -1};
  mju_normalize3(dir);
  for (int i = 0; i < 3; ++i) {
    model_->light_dir[i] = dir[i];
    model_->light_diffuse[i] = static_cast<float>(diffuse);
    model_->vis.headlight.ambient[i] = static_cast<float>(ambient);
  }
  // Front camera: +-1.5 cm in position and +-1 cm in the point it looks at.
  std::array<double, 3> pos = {0.65, 0.0, 0.42}, target = {0.2, 0.0, 0.0};
  if (options_.randomize_camera) {
    for (auto& v : pos) v += look.uniform(-0.015, 0.015);
    for (auto& v : target) v += look.uniform(-0.01, 0.01);
  }
  look_at(model_, front_cam_, pos, target);

  // The arm at home with a little joint noise.
  auto home = top_down_ik(kHomeTool, std::numbers::pi / 2);
  check(home.has_value(), "pick-place scene: the home pose is out of reach");
  for (int j = 0; j < kNumJoints - 1; ++j) data_->qpos[joint_qpos_[j]] = (*home)[j] + arm.uniform(-0.03, 0.03);
  data_->qpos[joint_qpos_[kNumJoints - 1]] = kHomeGripper;
  for (int j = 0; j < kNumJoints; ++j) data_->ctrl[j] = data_->qpos[joint_qpos_[j]];
}

eval::Observation PickPlaceEnv::reset(uint64_t seed) {
  mj_resetData(model_, data_);
  randomize(seed);
  mj_forward(model_, data_);
  bool contact = false;
  for (int i = 0; i < kSettleSteps; ++i) physics_step(contact);
  data_->time = 0;
  step_ = 0;
  done_ = false;
  started_ = true;
  success_hold_ = 0;
  clipped_ = 0;
  stage_steps_ = {};
  flags_ = {};
  return observe();
}

void PickPlaceEnv::physics_step(bool& contact_seen) {
  mj_step(model_, data_);
  contact_seen = contact_seen || touching(data_, cube_geom_, fixed_pad_) || touching(data_, cube_geom_, moving_pad_);
}

eval::StepResult PickPlaceEnv::step(std::span<const float> action) {
  check(started_, "pick-place env: step() before reset()");
  check(!done_, "pick-place env: step() after the episode ended; call reset()");
  check(action.size() == static_cast<size_t>(kNumJoints), "pick-place env: action has ", action.size(),
        " components, expected ", kNumJoints);
  eval::StepResult result;
  for (size_t j = 0; j < action.size(); ++j) {
    if (!std::isfinite(action[j])) {
      done_ = true;
      result.done = true;
      result.failure = "non-finite action at step " + std::to_string(step_) + " (" + kJointNames[j] + " = " +
                       std::to_string(action[j]) + ")";
      result.stages = flags_;
      result.observation = observe();
      return result;
    }
  }
  for (int j = 0; j < kNumJoints; ++j) {
    const double lo = to_lerobot(j, kJointLower[j]), hi = to_lerobot(j, kJointUpper[j]);
    double v = action[j];
    if (v < lo || v > hi) {
      ++clipped_;
      v = std::clamp(v, lo, hi);
    }
    // Clamp again in radians: the limits in LeRobot units are rounded to float.
    data_->ctrl[j] = std::clamp(from_lerobot(j, v), kJointLower[j], kJointUpper[j]);
  }
  // 30 Hz over 500 Hz physics: alternate 17/17/16 substeps so control step k ends exactly at
  // (k + 1) / control_hz.
  const auto substeps_until = [&](int64_t k) {
    return static_cast<int64_t>(std::floor(k * steps_per_second_ / options_.control_hz + 1e-9));
  };
  const int64_t n = substeps_until(step_ + 1) - substeps_until(step_);
  bool contact = false;
  for (int64_t i = 0; i < n; ++i) physics_step(contact);

  for (int i = 0; i < model_->nq; ++i) {
    if (!std::isfinite(data_->qpos[i])) {
      done_ = true;
      result.done = true;
      result.failure = "physics diverged at step " + std::to_string(step_);
      result.observation = observe();
      return result;
    }
  }
  const StageState now = stages_now();
  if ((contact || now.contact) && !flags_.contact) {
    flags_.contact = true;
    stage_steps_.contact = step_;
  }
  if (now.lifted && !flags_.lift) {
    flags_.lift = true;
    stage_steps_.lift = step_;
  }
  if (now.success && !flags_.success) {
    flags_.success = true;
    stage_steps_.success = step_;
  }
  ++step_;
  if (flags_.success) ++success_hold_;
  result.stages = flags_;
  if (flags_.success && success_hold_ > options_.steps_after_success) {
    done_ = true;
  } else if (step_ >= max_steps_) {
    done_ = true;
    if (!flags_.success) result.failure = "time limit";
  }
  result.done = done_;
  result.observation = observe();
  return result;
}

StageInputs PickPlaceEnv::stage_inputs() const {
  StageInputs in;
  in.fixed_pad_touch = touching(data_, cube_geom_, fixed_pad_);
  in.moving_pad_touch = touching(data_, cube_geom_, moving_pad_);
  const mjtNum* p = data_->xpos + 3 * cube_body_;
  in.cube_pos = {p[0], p[1], p[2]};
  // Lowest corner: the centre minus the half-extent along world z of the rotated box.
  const mjtNum* r = data_->xmat + 9 * cube_body_;
  in.cube_bottom = p[2] - kCubeHalf * (std::abs(r[6]) + std::abs(r[7]) + std::abs(r[8]));
  const mjtNum* v = data_->qvel + cube_dof_;
  in.cube_speed = std::sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
  const mjtNum* b = data_->xpos + 3 * target_body_;
  in.box_pos = {b[0], b[1], b[2]};
  in.table_z = 0;
  return in;
}

void PickPlaceEnv::forward() { mj_forward(model_, data_); }

std::vector<float> PickPlaceEnv::joint_state() const {
  std::vector<float> s(kNumJoints);
  for (int j = 0; j < kNumJoints; ++j) s[j] = to_lerobot(j, data_->qpos[joint_qpos_[j]]);
  return s;
}

int PickPlaceEnv::camera_id(const std::string& camera) const {
  const int id = camera == "front" ? front_cam_ : camera == "wrist" ? wrist_cam_ : -1;
  check(id >= 0, "pick-place env: no camera '", camera, "' (cameras: front, wrist)");
  return id;
}

eval::Image PickPlaceEnv::render(const std::string& camera) {
  const int id = camera_id(camera);
  if (!renderer_) build_renderer();
  eval::Image image;
  renderer_->render(model_, data_, id, image);
  return image;
}

std::vector<int> PickPlaceEnv::segment(const std::string& camera) {
  const int id = camera_id(camera);
  if (!renderer_) build_renderer();
  std::vector<int> geoms;
  renderer_->segment(model_, data_, id, geoms);
  return geoms;
}

std::vector<uint8_t> PickPlaceEnv::scene_classes(const std::string& camera) {
  const std::vector<int> geoms = segment(camera);
  // Class by body: the block, each distractor, the box, the arm (every body below `base`).
  std::vector<uint8_t> body_class(static_cast<size_t>(model_->nbody), kTableClass);
  const int base = id_of(model_, mjOBJ_BODY, "base");
  for (int b = 1; b < model_->nbody; ++b)
    if (model_->body_rootid[b] == base) body_class[static_cast<size_t>(b)] = kArmClass;
  body_class[static_cast<size_t>(target_body_)] = kBoxClass;
  const auto& palette = options_.palette;
  const auto block =
      std::find_if(palette.begin(), palette.end(), [&](const BlockColor& c) { return c.name == options_.color; });
  body_class[static_cast<size_t>(cube_body_)] = static_cast<uint8_t>(kFirstColorClass + (block - palette.begin()));
  for (size_t i = 0; i < distractor_body_.size(); ++i)
    body_class[static_cast<size_t>(distractor_body_[i])] =
        static_cast<uint8_t>(distractor_color_[i] < 0 ? int{kTableClass} : kFirstColorClass + distractor_color_[i]);
  std::vector<uint8_t> classes(geoms.size(), kNothingClass);
  for (size_t i = 0; i < geoms.size(); ++i)
    if (geoms[i] >= 0) classes[i] = body_class[static_cast<size_t>(model_->geom_bodyid[geoms[i]])];
  return classes;
}

eval::Observation PickPlaceEnv::observe() {
  eval::Observation o;
  o.step = step_;
  o.time = static_cast<double>(step_) / options_.control_hz;
  o.task = task();
  o.state = joint_state();
  if (options_.render) {
    renderer_->render(model_, data_, front_cam_, o.images["front"]);
    renderer_->render(model_, data_, wrist_cam_, o.images["wrist"]);
  }
  auto& pv = o.privileged;
  const mjtNum* p = data_->xpos + 3 * cube_body_;
  const mjtNum* qq = data_->xquat + 4 * cube_body_;
  const mjtNum* b = data_->xpos + 3 * target_body_;
  const mjtNum* t = data_->site_xpos + 3 * tcp_site_;
  for (int i = 0; i < 3; ++i) {
    pv.cube_pos[i] = p[i];
    pv.target_pos[i] = b[i];
    pv.tool_pos[i] = t[i];
  }
  pv.target_pos[2] += kBoxFloorThickness;
  for (int i = 0; i < 4; ++i) pv.cube_quat[i] = qq[i];
  return o;
}

}  // namespace fibertune::sim
