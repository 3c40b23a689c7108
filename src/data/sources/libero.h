// LIBERO demonstrations (Lifelong-Robot-Learning/LIBERO, one `<task>_demo.hdf5` per task) as
// LeRobot episodes, the way LeRobot's and OpenVLA's LIBERO conversions build them.
//
// ref: LIBERO scripts/create_dataset.py — data/demo_<i>/actions [T, 7] (delta pos, delta
// axis-angle, gripper -1 open / +1 close), data/demo_<i>/obs/{agentview_rgb, eye_in_hand_rgb}
// [T, H, W, 3] uint8, obs/ee_states [T, 6] (eef pos + axis-angle), obs/gripper_states [T, 2];
// the task text in the JSON attribute data.problem_info ("language_instruction").
//
// Per episode (one demo):
//   observation.images.image   agentview_rgb rotated 180 degrees (rows and columns flipped)
//   observation.images.image2  eye_in_hand_rgb rotated 180 degrees
//   observation.state          [T, 8] float32: ee_states (or ee_pos + ee_ori) + gripper_states
//   action                     [T, 7] float32
// The files store robosuite's OpenGL frames upside down; OpenVLA (experiments/robot/libero/
// libero_utils.py) and LeRobot (processor/env_processor.py) turn them upright with
// img[::-1, ::-1], and so does this source. The camera keys follow lerobot/libero (v3.0);
// physical-intelligence/libero (v2.0) calls them image / wrist_image, state, actions, so the
// keys are options.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "data/sources/episode_source.h"

namespace fibertune {

struct LiberoOptions {
  std::string image_key = "observation.images.image";   // from obs/agentview_rgb
  std::string wrist_key = "observation.images.image2";  // from obs/eye_in_hand_rgb
  std::string state_key = "observation.state";
  std::string action_key = "action";
  // Rotate images 180 degrees (upright). Off only to inspect the raw files.
  bool rotate_180 = true;
};

class LiberoSource final : public EpisodeSource {
 public:
  // Opens one LIBERO .hdf5 file or every *.hdf5 / *.h5 file of a folder (name order, one
  // task per file) and checks every demo's datasets for presence, dtype, shape and a common
  // length without reading their data. Throws fibertune::Error naming the file and object:
  // no data group or no demo_<n> groups, a missing dataset, a wrong shape, lengths that
  // differ, image sizes that differ between demos, or a problem_info that is not JSON.
  explicit LiberoSource(const std::filesystem::path& path, LiberoOptions options = {});

  int64_t num_episodes() const override { return static_cast<int64_t>(demos_.size()); }
  const std::vector<FeatureSpec>& features() const override { return features_; }
  // LIBERO's robosuite control rate is 20 Hz, but every published LeRobot conversion
  // (lerobot/libero, HuggingFaceVLA/libero, physical-intelligence/libero) declares fps 10;
  // this follows them so converted datasets line up with those.
  double fps() const override { return 10; }
  std::string robot_type() const override { return "panda"; }
  std::string describe(int64_t i) const override;
  Episode read_episode(int64_t i) const override;

  // The task text of each file: the `language_instruction` attribute of `data` when there is
  // one, else problem_info's "language_instruction" (a string, or a list of words or
  // characters that LIBERO joins), else libero_task_from_file_name().
  const std::vector<std::string>& file_tasks() const { return tasks_; }

 private:
  struct Demo {
    size_t file = 0;
    std::string group;  // "data/demo_3"
    int64_t length = 0;
    bool split_pose = false;  // ee_pos + ee_ori instead of ee_states
  };
  LiberoOptions options_;
  std::vector<std::filesystem::path> files_;
  std::vector<std::string> tasks_;
  std::vector<Demo> demos_;
  std::vector<FeatureSpec> features_;
};

// The task text LIBERO's file names carry: "KITCHEN_SCENE3_turn_on_the_stove_demo.hdf5" ->
// "turn on the stove" (leading all-caps scene words and the _demo suffix dropped).
std::string libero_task_from_file_name(const std::filesystem::path& path);

}  // namespace fibertune
