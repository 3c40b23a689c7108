// Tests of the pick-place benchmark: kinematics against MuJoCo, determinism, stage detection,
// rendering (colour at the cube's projected pixel, upright images), bad actions, the expert.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>
#include <map>
#include <numbers>
#include <string>
#include <vector>

#include "core/error.h"
#include "sim/expert.h"
#include "sim/kinematics.h"
#include "sim/pickplace_env.h"
#include "sim/scene.h"
#include "sim/stages.h"
#include "support/test_support.h"

namespace fibertune::sim {
namespace {

PickPlaceOptions fast_options(bool render = false) {
  PickPlaceOptions o;
  o.render = render;
  return o;
}

// Runs the expert for at most `steps` control steps; returns the joint trajectory.
std::vector<std::vector<float>> run_expert(PickPlaceEnv& env, uint64_t seed, int steps,
                                           std::vector<std::vector<uint8_t>>* images = nullptr) {
  ScriptedExpert expert;
  expert.reset(seed);
  eval::Observation obs = env.reset(seed);
  std::vector<std::vector<float>> states = {obs.state};
  for (int i = 0; i < steps; ++i) {
    const auto r = env.step(expert.plan(obs, 1)[0]);
    obs = r.observation;
    states.push_back(obs.state);
    if (images) {
      for (const auto& [name, image] : obs.images) images->push_back(image.rgb);
    }
    if (r.done) break;
  }
  return states;
}

TEST(SimKinematics, InverseThenForwardReturnsThePoint) {
  // The corners of the block and box regions, at the grasp, release and carry heights.
  for (double x : {0.15, 0.19, 0.22}) {
    for (double y : {-0.12, -0.03, 0.0, 0.07, 0.13}) {
      for (double z : {0.0165, 0.045, 0.065}) {
        const auto q = top_down_ik({x, y, z}, 0.3);
        ASSERT_TRUE(q.has_value()) << x << " " << y << " " << z;
        const auto p = tool_point({(*q)[0], (*q)[1], (*q)[2], (*q)[3]});
        EXPECT_NEAR(p[0], x, 1e-9);
        EXPECT_NEAR(p[1], y, 1e-9);
        EXPECT_NEAR(p[2], z, 1e-9);
      }
    }
  }
  EXPECT_FALSE(top_down_ik({0.6, 0, 0.05}, 0).has_value());  // out of reach
}

TEST(SimKinematics, ClosedFormMatchesMujocoAndPointsDown) {
  PickPlaceEnv env(fast_options());
  env.reset(3);
  const mjModel* m = env.model();
  mjData* d = env.data();
  const int site = mj_name2id(m, mjOBJ_SITE, "tcp");
  const int body = mj_name2id(m, mjOBJ_BODY, "gripper_body");
  for (const auto& p : std::vector<Vec3>{{0.15, -0.1, 0.02}, {0.2, 0.1, 0.06}, {0.22, 0.0, 0.03}}) {
    const auto q = top_down_ik(p, 1.0);
    ASSERT_TRUE(q.has_value());
    for (int j = 0; j < 5; ++j) d->qpos[m->jnt_qposadr[j]] = (*q)[j];
    env.forward();
    for (int i = 0; i < 3; ++i) EXPECT_NEAR(d->site_xpos[3 * site + i], p[i], 1e-9);
    // The roll axis (the gripper body's x) points straight down.
    EXPECT_NEAR(d->xmat[9 * body + 6], -1.0, 1e-9);
  }
}

TEST(SimKinematics, RollAlignsTheJawWithACubeFace) {
  for (double pan : {-0.8, 0.0, 0.6}) {
    for (double yaw : {-0.7, -0.2, 0.0, 0.4, 0.78}) {
      const double roll = roll_for_cube(pan, yaw);
      EXPECT_LE(std::abs(roll), std::numbers::pi / 4 + 1e-12);
      // The opening direction (pan + pi/2 - roll) is a face normal: a multiple of pi/2 from yaw.
      const double rel = (pan + std::numbers::pi / 2 - roll - yaw) / (std::numbers::pi / 2);
      EXPECT_NEAR(rel, std::round(rel), 1e-9);
    }
  }
}

TEST(SimEnv, SameSeedGivesIdenticalTrajectoryAndImages) {
  PickPlaceEnv a(fast_options(true)), b(fast_options(true));
  std::vector<std::vector<uint8_t>> images_a, images_b;
  const auto ta = run_expert(a, 42, 40, &images_a);
  const auto tb = run_expert(b, 42, 40, &images_b);
  ASSERT_EQ(ta.size(), tb.size());
  for (size_t i = 0; i < ta.size(); ++i) EXPECT_EQ(ta[i], tb[i]) << "step " << i;  // bit-identical
  ASSERT_EQ(images_a.size(), images_b.size());
  ASSERT_FALSE(images_a.empty());
  for (size_t i = 0; i < images_a.size(); ++i) EXPECT_TRUE(images_a[i] == images_b[i]) << "image " << i;
  // Resetting the same environment replays the episode too.
  const auto tc = run_expert(a, 42, 40);
  EXPECT_EQ(ta, tc);
  // Another seed moves the block.
  const auto o1 = a.reset(42).privileged.cube_pos, o2 = a.reset(43).privileged.cube_pos;
  EXPECT_NE(o1, o2);
}

TEST(SimEnv, ControlStepsRunAt30HzOver2msPhysics) {
  PickPlaceEnv env(fast_options());
  eval::Observation obs = env.reset(1);
  for (int i = 0; i < 30; ++i) obs = env.step(obs.state).observation;
  EXPECT_NEAR(env.data()->time, 1.0, 1e-9);  // 500 physics steps
  EXPECT_EQ(obs.step, 30);
  EXPECT_DOUBLE_EQ(obs.time, 1.0);
  EXPECT_EQ(env.max_steps(), 300);
}

TEST(SimEnv, OutOfRangeActionsAreClippedToTheJointLimits) {
  PickPlaceEnv env(fast_options());
  env.reset(5);
  const std::vector<float> wild = {500, -500, 1e6f, -1e6f, 400, 250};
  const auto r = env.step(wild);
  EXPECT_FALSE(r.done);
  EXPECT_EQ(env.clipped_actions(), 6);
  for (int j = 0; j < kNumJoints; ++j) {
    const double ctrl = env.data()->ctrl[j];
    EXPECT_GE(ctrl, kJointLower[j] - 1e-12);
    EXPECT_LE(ctrl, kJointUpper[j] + 1e-12);
  }
  EXPECT_DOUBLE_EQ(env.data()->ctrl[0], kJointUpper[0]);
  EXPECT_DOUBLE_EQ(env.data()->ctrl[1], kJointLower[1]);
  EXPECT_DOUBLE_EQ(env.data()->ctrl[5], kJointUpper[5]);  // gripper 250 -> 100 (fully open)
}

TEST(SimEnv, NonFiniteActionEndsTheEpisodeAsAFailure) {
  PickPlaceEnv env(fast_options());
  eval::Observation obs = env.reset(5);
  auto action = obs.state;
  action[2] = std::numeric_limits<float>::quiet_NaN();
  const auto r = env.step(action);
  EXPECT_TRUE(r.done);
  EXPECT_NE(r.failure.find("non-finite action at step 0 (elbow_flex"), std::string::npos) << r.failure;
  EXPECT_FALSE(r.stages.success);
  EXPECT_THROW(env.step(obs.state), Error);  // stepping a finished episode is misuse
  env.reset(5);
  action[2] = std::numeric_limits<float>::infinity();
  EXPECT_TRUE(env.step(action).done);
}

TEST(SimEnv, MisuseIsAnErrorNotACrash) {
  PickPlaceEnv env(fast_options());
  EXPECT_THROW(env.step(std::vector<float>(6, 0.f)), Error);  // before reset
  env.reset(1);
  try {
    env.step(std::vector<float>(5, 0.f));
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("5 components, expected 6"), std::string::npos);
  }
  try {
    env.set_condition("teal");
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("palette: yellow, orange, purple, green"), std::string::npos);
  }
  EXPECT_THROW(parse_gl_backend("vulkan"), Error);
  PickPlaceOptions bad = fast_options();
  bad.scene.image_width = 4;
  EXPECT_THROW(PickPlaceEnv{bad}, Error);
}

TEST(SimEnv, TimeLimitEndsTheEpisode) {
  PickPlaceOptions o = fast_options();
  o.episode_seconds = 0.5;
  PickPlaceEnv env(o);
  eval::Observation obs = env.reset(2);
  eval::StepResult r;
  int steps = 0;
  while (!r.done) {
    r = env.step(obs.state);
    ++steps;
  }
  EXPECT_EQ(steps, 15);
  EXPECT_EQ(r.failure, "time limit");
  EXPECT_EQ(env.stage_steps().success, -1);
}

TEST(SimStages, DetectorsOnConstructedInputs) {
  StageInputs in;
  in.box_pos = {0.2, 0.1, 0};
  in.cube_pos = {0.2, -0.1, kCubeHalf};
  in.cube_bottom = 0;
  auto s = detect_stages(in);
  EXPECT_FALSE(s.contact || s.held || s.lifted || s.in_box || s.success);

  in.fixed_pad_touch = true;
  s = detect_stages(in);
  EXPECT_TRUE(s.contact);
  EXPECT_FALSE(s.held);

  in.moving_pad_touch = true;
  in.cube_bottom = 0.0299;
  in.cube_pos[2] = in.cube_bottom + kCubeHalf;
  s = detect_stages(in);
  EXPECT_TRUE(s.held);
  EXPECT_FALSE(s.lifted);  // just under 3 cm
  in.cube_bottom = 0.0301;
  EXPECT_TRUE(detect_stages(in).lifted);
  in.fixed_pad_touch = false;  // one pad only: not held, so not lifted
  EXPECT_FALSE(detect_stages(in).lifted);

  // In the box, resting, released: success; touched, moving, outside or above the rim: not.
  in = {};
  in.box_pos = {0.2, 0.1, 0};
  in.cube_pos = {0.2 + kBoxInnerHalf - 0.001, 0.1, kBoxFloorThickness + kCubeHalf};
  EXPECT_TRUE(detect_stages(in).success);
  in.moving_pad_touch = true;
  EXPECT_TRUE(detect_stages(in).in_box);
  EXPECT_FALSE(detect_stages(in).success);
  in.moving_pad_touch = false;
  in.cube_speed = 0.2;
  EXPECT_FALSE(detect_stages(in).success);
  in.cube_speed = 0;
  in.cube_pos[0] = 0.2 + kBoxInnerHalf + 0.001;
  EXPECT_FALSE(detect_stages(in).in_box);
  in.cube_pos[0] = 0.2;
  in.cube_pos[2] = kBoxFloorThickness + kBoxWallHeight + 0.001;
  EXPECT_FALSE(detect_stages(in).in_box);
}

TEST(SimStages, DetectorsOnConstructedSimulatorStates) {
  PickPlaceEnv env(fast_options());
  const eval::Observation obs = env.reset(9);
  EXPECT_FALSE(env.stages_now().contact);
  EXPECT_FALSE(env.stages_now().in_box);
  // Put the cube on the box floor: in the box, released and at rest.
  mjData* d = env.data();
  const int qadr = env.model()->jnt_qposadr[mj_name2id(env.model(), mjOBJ_JOINT, "cube")];
  d->qpos[qadr + 0] = obs.privileged.target_pos[0];
  d->qpos[qadr + 1] = obs.privileged.target_pos[1];
  d->qpos[qadr + 2] = obs.privileged.target_pos[2] + kCubeHalf;
  env.forward();
  const auto s = env.stages_now();
  EXPECT_TRUE(s.in_box);
  EXPECT_TRUE(s.success);
  EXPECT_NEAR(env.stage_inputs().cube_bottom, obs.privileged.target_pos[2], 1e-9);
}

// Projects a world point into camera `cam` (MuJoCo cameras look along -z, y up), pixel
// coordinates with rows from the top.
std::array<double, 2> project(const mjModel* m, const mjData* d, int cam, const double p[3], int width, int height) {
  const mjtNum* c = d->cam_xpos + 3 * cam;
  const mjtNum* r = d->cam_xmat + 9 * cam;  // columns: camera x, y, z in world
  double v[3] = {p[0] - c[0], p[1] - c[1], p[2] - c[2]};
  double x = 0, y = 0, z = 0;
  for (int i = 0; i < 3; ++i) {
    x += r[3 * i + 0] * v[i];
    y += r[3 * i + 1] * v[i];
    z += r[3 * i + 2] * v[i];
  }
  const double f = 0.5 * height / std::tan(m->cam_fovy[cam] * std::numbers::pi / 360);
  return {0.5 * width + f * x / -z, 0.5 * height - f * y / -z};
}

TEST(SimRender, CubeHasItsColourAtItsProjectedPixelAndImagesAreUpright) {
  PickPlaceEnv env(fast_options(true));
  const auto palette = default_palette();
  const int cam = mj_name2id(env.model(), mjOBJ_CAMERA, "front");
  for (const auto& color : palette) {
    env.set_condition(color.name);
    const eval::Observation obs = env.reset(11);
    const eval::Image& img = obs.images.at("front");
    ASSERT_EQ(img.width, 128);
    ASSERT_EQ(img.height, 128);
    ASSERT_EQ(img.rgb.size(), 128u * 128u * 3u);
    const double top[3] = {obs.privileged.cube_pos[0], obs.privileged.cube_pos[1],
                           obs.privileged.cube_pos[2] + kCubeHalf * 0.9};
    const auto px = project(env.model(), env.data(), cam, top, img.width, img.height);
    const int u = static_cast<int>(std::lround(px[0])), v = static_cast<int>(std::lround(px[1]));
    ASSERT_TRUE(u >= 0 && u < img.width && v >= 0 && v < img.height);
    const uint8_t* rgb = img.rgb.data() + (static_cast<size_t>(v) * img.width + u) * 3;
    // Lighting scales brightness; the chromaticity must be nearest the block's own colour.
    const auto chroma = [](double r, double g, double b) {
      const double s = r + g + b + 1e-9;
      return std::array<double, 3>{r / s, g / s, b / s};
    };
    const auto seen = chroma(rgb[0], rgb[1], rgb[2]);
    std::string nearest;
    double best = 1e9;
    for (const auto& c : palette) {
      const auto k = chroma(c.rgb.r, c.rgb.g, c.rgb.b);
      const double dist = std::hypot(seen[0] - k[0], seen[1] - k[1], seen[2] - k[2]);
      if (dist < best) {
        best = dist;
        nearest = c.name;
      }
    }
    EXPECT_EQ(nearest, color.name) << "pixel " << u << "," << v << " = " << int(rgb[0]) << " " << int(rgb[1]) << " "
                                   << int(rgb[2]);
    // Upright: the sky (nothing, black) is at the top, the grey table at the bottom.
    const uint8_t* top_row = img.rgb.data() + (2 * img.width + 2) * 3;
    const uint8_t* bottom_row = img.rgb.data() + ((img.height - 3) * img.width + 2) * 3;
    EXPECT_LT(top_row[0] + top_row[1] + top_row[2], bottom_row[0] + bottom_row[1] + bottom_row[2]);
  }
}

TEST(SimRender, SegmentationNamesTheGeomAtEachPixel) {
  // The cube's projected top is the cube geom, the sky is no geom, every other id is a model
  // geom, and the cube covers the pixels whose colour is the cube's.
  PickPlaceEnv env(fast_options(true));
  const eval::Observation obs = env.reset(11);
  const int cam = mj_name2id(env.model(), mjOBJ_CAMERA, "front");
  const auto geoms = env.segment("front");
  const eval::Image& img = obs.images.at("front");
  ASSERT_EQ(geoms.size(), static_cast<size_t>(img.width) * img.height);
  const double top[3] = {obs.privileged.cube_pos[0], obs.privileged.cube_pos[1],
                         obs.privileged.cube_pos[2] + kCubeHalf * 0.9};
  const auto px = project(env.model(), env.data(), cam, top, img.width, img.height);
  const auto at = [&](long u, long v) { return geoms[static_cast<size_t>(v) * img.width + u]; };
  EXPECT_EQ(at(std::lround(px[0]), std::lround(px[1])), env.cube_geom());
  EXPECT_EQ(at(2, 2), -1);  // the sky, as in the RGB test above
  int64_t cube_pixels = 0, yellow = 0;
  for (size_t i = 0; i < geoms.size(); ++i) {
    EXPECT_GE(geoms[i], -1);
    EXPECT_LT(geoms[i], env.model()->ngeom);
    if (geoms[i] != env.cube_geom()) continue;
    ++cube_pixels;
    const uint8_t* rgb = img.rgb.data() + 3 * i;  // the yellow block: red and green over blue
    yellow += rgb[0] > rgb[2] + 40 && rgb[1] > rgb[2] + 40;
  }
  EXPECT_GE(yellow, cube_pixels * 9 / 10) << yellow << " of " << cube_pixels;
  EXPECT_GT(cube_pixels, 4);
  EXPECT_LT(cube_pixels, img.width * img.height / 20);
  // Segmentation leaves the colour rendering as it was.
  const eval::Image again = env.render("front");
  EXPECT_EQ(again.rgb, img.rgb);
  EXPECT_THROW(env.segment("top"), Error);
}

TEST(SimRender, SceneClassesLabelBlocksByColourAndEveryPartByRole) {
  // The task block's pixels carry its colour's class, each distractor's pixels its own colour's
  // class, the sky is nothing, and the arm, the box and the table all appear.
  PickPlaceOptions o = fast_options(true);
  o.scene.num_distractors = 2;
  PickPlaceEnv env(o);
  env.set_condition("cyan");
  env.reset(5);
  const auto geoms = env.segment("front");
  const auto classes = env.scene_classes("front");
  ASSERT_EQ(classes.size(), geoms.size());
  const auto palette = default_palette();
  EXPECT_EQ(env.num_scene_classes(), kFirstColorClass + static_cast<int>(palette.size()));
  const mjModel* m = env.model();
  const auto colour_class = [&](int geom) {
    const float* rgba = m->geom_rgba + 4 * geom;
    for (size_t k = 0; k < palette.size(); ++k)
      if (palette[k].rgb.r == rgba[0] && palette[k].rgb.g == rgba[1] && palette[k].rgb.b == rgba[2])
        return static_cast<int>(kFirstColorClass + k);
    return -1;
  };
  std::map<int, int64_t> count;
  for (size_t i = 0; i < classes.size(); ++i) {
    ++count[classes[i]];
    ASSERT_LT(classes[i], env.num_scene_classes());
    if (geoms[i] < 0) {
      EXPECT_EQ(classes[i], kNothingClass);
      continue;
    }
    const std::string body = mj_id2name(m, mjOBJ_BODY, m->geom_bodyid[geoms[i]]);
    if (body == "cube" || body.starts_with("distractor")) {
      EXPECT_EQ(classes[i], colour_class(geoms[i])) << body;
    }
  }
  const int cyan = kFirstColorClass + 6;
  ASSERT_EQ(palette[6].name, "cyan");
  EXPECT_GT(count[cyan], 4);
  for (int c : {int(kNothingClass), int(kTableClass), int(kArmClass), int(kBoxClass)}) EXPECT_GT(count[c], 0) << c;
  int64_t distractor_pixels = 0;
  for (const auto& [c, n] : count)
    if (c >= kFirstColorClass && c != cyan) distractor_pixels += n;
  EXPECT_GT(distractor_pixels, 4);
}

TEST(SimRender, EglBackendRendersTheSameScene) {
  // MuJoCo binds to one GL platform per process; ctest runs each test in its own process, a
  // direct run of the whole binary has already loaded OSMesa.
  PickPlaceOptions o = fast_options(true);
  o.renderer = GlBackend::kEgl;
  try {
    PickPlaceEnv env(o);
    const eval::Observation obs = env.reset(11);
    const eval::Image& img = obs.images.at("front");
    ASSERT_EQ(img.rgb.size(), 128u * 128u * 3u);
    uint64_t sum = 0;
    for (uint8_t c : img.rgb) sum += c;
    EXPECT_GT(sum, 128u * 128u * 3u * 40u);  // a lit scene, not a blank buffer
  } catch (const Error& e) {
    const std::string what = e.what();
    if (what.find("already renders with osmesa") != std::string::npos || what.find("cannot load") != std::string::npos)
      GTEST_SKIP() << what;
    FAIL() << what;
  }
}

TEST(SimScene, DistractorsAreOtherColoursAwayFromTheBlock) {
  PickPlaceOptions o = fast_options();
  o.scene.num_distractors = 3;
  PickPlaceEnv env(o);
  const eval::Observation obs = env.reset(21);
  const mjModel* m = env.model();
  const mjData* d = env.data();
  const int cube_geom = mj_name2id(m, mjOBJ_GEOM, "cube");
  for (int i = 0; i < 3; ++i) {
    const std::string name = "distractor" + std::to_string(i);
    const int body = mj_name2id(m, mjOBJ_BODY, name.c_str());
    const int geom = mj_name2id(m, mjOBJ_GEOM, name.c_str());
    ASSERT_GE(body, 0);
    const double* p = d->xpos + 3 * body;
    EXPECT_GT(std::hypot(p[0] - obs.privileged.cube_pos[0], p[1] - obs.privileged.cube_pos[1]), 0.07);
    EXPECT_NEAR(p[2], kCubeHalf, 2e-3);  // resting on the table
    const float* a = m->geom_rgba + 4 * geom;
    const float* b = m->geom_rgba + 4 * cube_geom;
    EXPECT_FALSE(a[0] == b[0] && a[1] == b[1] && a[2] == b[2]) << name << " has the block's colour";
  }
}

TEST(SimScene, ShippedMjcfMatchesTheCode) {
  // assets/sim/so101_pickplace.xml is regenerated by `fibertune sim mjcf --out ...`.
  const std::filesystem::path shipped =
      std::filesystem::path(FIBERTUNE_TEST_DATA_DIR) / ".." / ".." / "assets" / "sim" / "so101_pickplace.xml";
  const std::string text = testing::read_bytes(shipped);
  ASSERT_FALSE(text.empty()) << shipped;
  EXPECT_EQ(text, build_mjcf({})) << "regenerate with: fibertune sim mjcf --out " << shipped;
}

TEST(SimScene, PaletteParsing) {
  const auto p = parse_palette("red=1,0,0;teal=0,0.5,0.5,heldout");
  ASSERT_EQ(p.size(), 2u);
  EXPECT_EQ(p[1].name, "teal");
  EXPECT_TRUE(p[1].held_out);
  EXPECT_FLOAT_EQ(p[1].rgb.g, 0.5f);
  EXPECT_THROW(parse_palette("red=1,0"), Error);
  EXPECT_THROW(parse_palette("red=2,0,0"), Error);
  EXPECT_THROW(parse_palette("red=1,0,0;red=0,1,0"), Error);
}

TEST(SimExpert, SucceedsOnEveryColour) {
  PickPlaceEnv env(fast_options());
  ScriptedExpert expert;
  for (const auto& color : default_palette()) {
    env.set_condition(color.name);
    for (uint64_t seed = 100; seed < 103; ++seed) {
      expert.reset(seed);
      eval::Observation obs = env.reset(seed);
      eval::StepResult r;
      while (!r.done) {
        r = env.step(expert.plan(obs, 1)[0]);
        obs = r.observation;
      }
      const auto& st = env.stage_steps();
      EXPECT_GE(st.success, 0) << color.name << " seed " << seed << ": " << r.failure;
      EXPECT_GE(st.contact, 0);
      EXPECT_GE(st.lift, st.contact);
      EXPECT_GT(st.success, st.lift);
      EXPECT_EQ(env.clipped_actions(), 0);
    }
  }
}

// Runs one expert episode to its end; returns the environment's stage steps.
eval::StageSteps expert_episode(PickPlaceEnv& env, ScriptedExpert& expert, uint64_t seed,
                                std::vector<eval::Observation>* observations = nullptr) {
  expert.reset(seed);
  eval::Observation obs = env.reset(seed);
  eval::StepResult r;
  while (!r.done) {
    if (observations) observations->push_back(obs);
    r = env.step(expert.plan(obs, 1)[0]);
    obs = r.observation;
  }
  return env.stage_steps();
}

TEST(SimExpert, GraspHoldsAcrossTheAimWindowItsOptionsDocument) {
  // ExpertOptions::aim_offset: the grasp holds for aims from -16 to +5 mm, and the default
  // sits in the middle. The window's inner edges, a few episodes each.
  PickPlaceEnv env(fast_options());
  for (const double aim : {-0.013, -0.005, 0.003}) {
    ExpertOptions o;
    o.aim_offset = aim;
    ScriptedExpert expert(o);
    for (uint64_t seed = 300; seed < 304; ++seed)
      EXPECT_GE(expert_episode(env, expert, seed).success, 0) << "aim " << aim << " seed " << seed;
  }
  ExpertOptions outside;
  outside.aim_offset = 0.012;  // the fixed pad lands on the block
  ScriptedExpert expert(outside);
  int lifted = 0;
  for (uint64_t seed = 300; seed < 304; ++seed) lifted += expert_episode(env, expert, seed).lift >= 0;
  EXPECT_LE(lifted, 1);
}

TEST(SimExpert, LiftsAsSoonAsTheJawStopsOnTheBlock) {
  // A single-frame policy cannot see how long the jaw has been shut: the demonstrations must
  // not hold still there. Within 3 steps of the jaw stopping the tool has risen >= 4 mm.
  PickPlaceEnv env(fast_options());
  ScriptedExpert expert;
  for (uint64_t seed = 310; seed < 314; ++seed) {
    std::vector<eval::Observation> obs;
    ASSERT_GE(expert_episode(env, expert, seed, &obs).success, 0);
    // The first step, once the jaw is closing (falling >= 1 unit a step), that it fell < 0.3.
    size_t stop = 0;
    bool closing = false;
    for (size_t t = 1; t < obs.size() && !stop; ++t) {
      const double fall = obs[t - 1].state[5] - obs[t].state[5];
      if (closing && fall < 0.3) stop = t;
      closing = closing || fall >= 1;
    }
    ASSERT_GT(stop, 0u) << "seed " << seed;
    ASSERT_LT(stop + 3, obs.size());
    const double rise = obs[stop + 3].privileged.tool_pos[2] - obs[stop].privileged.tool_pos[2];
    EXPECT_GE(rise, 0.004) << "seed " << seed << ": jaw stopped at step " << stop;
  }
}

TEST(SimLayout, MirroredReflectsTheSameDrawsAndTheExpertSolvesIt) {
  PickPlaceOptions standard = fast_options(), mirrored = fast_options();
  mirrored.layout = Layout::kMirrored;
  PickPlaceEnv a(standard), b(mirrored);
  ScriptedExpert expert;
  for (uint64_t seed = 200; seed < 203; ++seed) {
    const eval::Observation oa = a.reset(seed), ob = b.reset(seed);
    EXPECT_NEAR(ob.privileged.cube_pos[0], oa.privileged.cube_pos[0], 1e-9);
    EXPECT_NEAR(ob.privileged.cube_pos[1], -oa.privileged.cube_pos[1], 1e-9);
    EXPECT_NEAR(ob.privileged.target_pos[1], -oa.privileged.target_pos[1], 1e-9);
    EXPECT_LT(ob.privileged.cube_pos[1] * ob.privileged.target_pos[1], 0.0);  // opposite sides
    expert.reset(seed);
    eval::Observation obs = ob;
    eval::StepResult r;
    while (!r.done) {
      r = b.step(expert.plan(obs, 1)[0]);
      obs = r.observation;
    }
    EXPECT_GE(b.stage_steps().success, 0) << "mirrored seed " << seed << ": " << r.failure;
    EXPECT_EQ(b.clipped_actions(), 0);
  }
  for (const Layout layout : kAllLayouts) EXPECT_EQ(parse_layout(layout_name(layout)), layout);
  EXPECT_STREQ(layout_name(Layout::kNearBox), "near-box");
  EXPECT_THROW(parse_layout("left"), Error);
}

TEST(SimLayout, NearBoxKeepsTheBlockAndMovesTheBoxNearerTheArm) {
  PickPlaceOptions standard = fast_options(), near = fast_options();
  near.layout = Layout::kNearBox;
  PickPlaceEnv a(standard), b(near);
  ScriptedExpert expert;
  for (uint64_t seed = 200; seed < 203; ++seed) {
    const eval::Observation oa = a.reset(seed), ob = b.reset(seed);
    EXPECT_NEAR(ob.privileged.cube_pos[0], oa.privileged.cube_pos[0], 1e-9);
    EXPECT_NEAR(ob.privileged.cube_pos[1], oa.privileged.cube_pos[1], 1e-9);
    const auto& sb = oa.privileged.target_pos;
    const auto& nb = ob.privileged.target_pos;
    EXPECT_GT(std::hypot(sb[0] - nb[0], sb[1] - nb[1]), 0.03) << "seed " << seed;
    EXPECT_LT(std::hypot(nb[0] - kPanAxisX, nb[1]), std::hypot(sb[0] - kPanAxisX, sb[1]));
    EXPECT_GE(expert_episode(b, expert, seed).success, 0) << "near-box seed " << seed;
    EXPECT_EQ(b.clipped_actions(), 0);
  }
}

TEST(SimLayout, BlockYawIsWithin25DegreesOfFacingTheArm) {
  // The jaw roll that fits the block then never jumps between two faces.
  PickPlaceEnv env(fast_options());
  for (uint64_t seed = 0; seed < 50; ++seed) {
    const auto& pv = env.reset(seed).privileged;
    const double pan = std::atan2(pv.cube_pos[1], pv.cube_pos[0] - kPanAxisX);
    const double roll = roll_for_cube(
        pan, std::atan2(2 * pv.cube_quat[0] * pv.cube_quat[3], 1 - 2 * pv.cube_quat[3] * pv.cube_quat[3]));
    EXPECT_LE(std::abs(roll), 25 * std::numbers::pi / 180 + 1e-6) << "seed " << seed;
  }
}

}  // namespace
}  // namespace fibertune::sim
