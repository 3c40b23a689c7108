// Recording scripted demonstrations as a LeRobot v3.0 dataset: the paper's source set is 90
// episodes, 30 per in-distribution colour (yellow, orange, purple). ref: paper Section 4.3,
// Table C.2 ("90 SO-101 demonstrations").
//
// Each frame t holds the observation before action t and that action (LeRobot's convention):
// observation.images.front / .wrist (video, or PNG `image` features), observation.state [6] float32 and action [6]
// float32 in LeRobot SO-101 units, named shoulder_pan.pos .. gripper.pos. Only successful
// expert episodes are kept; a failed attempt is skipped and counted, and the next attempt
// seed is used, so the dataset always has the requested number of episodes.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "data/episode.h"
#include "data/lerobot/info.h"
#include "io/video/writer.h"
#include "sim/expert.h"
#include "sim/pickplace_env.h"

namespace fibertune::sim {

struct RecordOptions {
  int64_t episodes = 90;
  std::vector<std::string> colors = {"yellow", "orange", "purple"};  // round robin
  uint64_t seed = 0;
  std::filesystem::path out;
  PickPlaceOptions env;  // render is forced on; steps_after_success as given here
  // Distractor cubes per episode, in turn for each colour (episode e has colour
  // colors[e % C] and distractor_counts[(e / C) % size]), so every colour sees every count;
  // empty: env.scene.num_distractors for all. A mixture of scene variants in one dataset.
  std::vector<int> distractor_counts;
  ExpertOptions expert;
  int steps_after_success = 15;  // frames kept after success (the arm retreating)
  // Std (degrees) of the slowly varying noise added to the executed arm joints; the recorded
  // action stays the expert's target (DART; recorder.cpp). 0: the expert's own motion.
  double action_noise_deg = 0;
  int64_t max_attempts_per_episode = 5;
  // kVideo (LeRobot's default), or kImage: PNG frames in the data files, which builds without
  // FFmpeg read (docs/gpu.md).
  FeatureType camera_type = FeatureType::kVideo;
  video::WriterOptions video;
  std::function<void(int64_t done, int64_t total)> progress;
};

struct RecordSummary {
  int64_t episodes = 0;
  int64_t frames = 0;
  int64_t failed_attempts = 0;
};

// Runs one expert episode of `color` from `seed` and returns it as an Episode; `success`
// tells whether the expert completed the task. `env` must render. With action_noise_deg > 0
// the executed joints are perturbed (RecordOptions::action_noise_deg), seeded by `seed`.
Episode record_episode(PickPlaceEnv& env, ScriptedExpert& expert, const std::string& color, uint64_t seed,
                       bool& success, double action_noise_deg = 0);

// Writes the dataset to options.out (atomically, via LeRobotWriter). Throws fibertune::Error
// if the folder exists, an option is out of range, or the expert fails an episode
// max_attempts_per_episode times in a row.
RecordSummary record_demonstrations(const RecordOptions& options);

// The seed of attempt `attempt` at a `color` episode: attempts per colour draw consecutive
// indices, so a colour's episodes do not depend on the others'.
uint64_t demonstration_seed(uint64_t base, const std::string& color, int64_t attempt);

// The recorded dataset's features (shared with tests and the CLI help).
std::vector<FeatureSpec> demonstration_features(int width, int height, FeatureType camera_type = FeatureType::kVideo);

}  // namespace fibertune::sim
