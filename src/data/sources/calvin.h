// CALVIN play data (mees/calvin, one folder such as task_ABC_D/training/) as LeRobot
// episodes.
//
// ref: calvin_env datarenderer.py and calvin_agent datasets/disk_dataset.py — one
// `episode_%07d.npz` per frame (global frame index) with rgb_static [200, 200, 3],
// rgb_gripper [84, 84, 3] uint8, robot_obs [15] (tcp pos, tcp euler, gripper width, 7 joints,
// gripper action), scene_obs [24], actions [7] (absolute tcp pose + gripper) and rel_actions
// [7] (scaled deltas, clipped to [-1, 1], + gripper); ep_start_end_ids.npy holds the
// contiguous recorded segments [start, end] (inclusive); lang_annotations/auto_lang_ann.npy
// a pickled dict whose info.indx are the (start, end) windows (inclusive, as disk_dataset.py
// reads them) that language.ann describes.
//
// An episode is one language window (task = its annotation) when auto_lang_ann.npy exists,
// else one recorded segment of ep_start_end_ids.npy, whose task is the `unannotated_task`
// text (LeRobot needs a task per episode). Windows may overlap; each is its own episode.
//   observation.images.static         rgb_static
//   observation.images.gripper        rgb_gripper (a different size: fine)
//   observation.state                 robot_obs [15] float32
//   observation.environment_state     scene_obs [24] float32 (when the frames have it)
//   action                            rel_actions (default) or actions [7] float32
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "data/sources/episode_source.h"

namespace fibertune {

struct CalvinOptions {
  std::string static_key = "observation.images.static";
  std::string gripper_key = "observation.images.gripper";
  std::string state_key = "observation.state";
  std::string environment_key = "observation.environment_state";  // empty: leave scene_obs out
  std::string action_key = "action";
  // Which npz array becomes `action`: "rel_actions" (what CALVIN's baselines train on) or
  // "actions" (absolute).
  std::string action_source = "rel_actions";
  // Use the language windows when lang_annotations/auto_lang_ann.npy exists.
  bool use_language = true;
  std::string lang_folder = "lang_annotations";
  std::string unannotated_task = "play";
};

class CalvinSource final : public EpisodeSource {
 public:
  // Scans `dir` for episode_XXXXXXX.npz frames and reads the episode windows (see above);
  // reads the first frame for the feature shapes. Throws fibertune::Error naming the file:
  // no frames, neither annotations nor ep_start_end_ids.npy, a malformed annotation dict
  // (missing key, ann and indx of different lengths, start > end), a frame a window needs
  // that is missing, or a first frame without the required arrays.
  explicit CalvinSource(const std::filesystem::path& dir, CalvinOptions options = {});

  int64_t num_episodes() const override { return static_cast<int64_t>(windows_.size()); }
  const std::vector<FeatureSpec>& features() const override { return features_; }
  double fps() const override { return 30; }  // ref: calvin_env conf: control at 30 Hz
  std::string robot_type() const override { return "panda"; }
  std::string describe(int64_t i) const override;
  // Reads every frame of the window. Errors name the npz file and array: a missing array,
  // a shape or dtype different from the first frame's, a corrupt member.
  Episode read_episode(int64_t i) const override;

  struct Window {
    int64_t start = 0;  // first frame index
    int64_t end = 0;    // last frame index (inclusive)
    std::string task;
  };
  const std::vector<Window>& windows() const { return windows_; }
  // Whether the windows came from auto_lang_ann.npy (else ep_start_end_ids.npy).
  bool annotated() const { return annotated_; }

 private:
  std::filesystem::path frame_path(int64_t index) const;

  CalvinOptions options_;
  std::filesystem::path dir_;
  std::map<int64_t, std::filesystem::path> frames_;
  std::vector<Window> windows_;
  bool annotated_ = false;
  bool has_environment_ = false;
  std::vector<FeatureSpec> features_;
};

}  // namespace fibertune
