// The features the paper's diagnostics read (Section 4.4), extracted from a trained checkpoint
// on frames of a dataset: the hooked visual tokens, the teacher's tokens of the same camera
// image, the normalised first action of each frame's chunk (the online probe's target), and the
// block colour named by each frame's task, for colour decodability.
//
//   checkpoint -> policy + processor (the training preprocessing, eval/model_policy.h's path)
//   dataset frames -> Loader (the processor's cameras, image size, statistics, offsets)
//   -> Policy::forward_train(hook) -> tokens [N, T, d];  Teacher::encode -> [N, T, d_t]
//
// The names match `fibertune diagnose --features` (in.tokens, in.teacher, in.actions) so a
// dump of these is a valid input there.
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "models/policy.h"
#include "models/teacher.h"

namespace fibertune::eval {

struct FeatureOptions {
  std::vector<int64_t> episodes;    // dataset episodes to draw from; empty: all
  int64_t max_frames = 512;         // frames kept, spread evenly over the episodes' frames
  PolicyHook hook;                  // layer (-1: the policy's default) and camera slot
  TeacherOptions teacher;           // empty weights: a random teacher (a warning says so)
  std::vector<std::string> colors;  // labels: the first of these words in a frame's task
  // When set, the policy reads this instruction instead of each frame's task (the labels still
  // come from the task). pi0.5's prefix attends both ways, so the image tokens at the hook also
  // see the prompt; a prompt without the colour word makes colour decodability a measure of
  // what the tokens took from the image.
  std::string prompt;
  int64_t batch_size = 16;
  std::string device = "cpu";
};

struct FeatureSet {
  torch::Tensor tokens;   // [N, T, d] float32
  torch::Tensor teacher;  // [N, T, d_t] float32, paired to the student's T
  torch::Tensor actions;  // [N, k] float32: the first action of the chunk, normalised
  torch::Tensor colors;   // [N] int64 index into `colors`, -1 where the task names none
  torch::Tensor frames;   // [N] int64 global frame indices
  std::vector<std::string> color_names;
};

// Throws fibertune::Error naming the checkpoint, dataset or option that does not fit (an
// unknown episode, a camera the dataset lacks, a hook outside the policy).
FeatureSet extract_features(const std::filesystem::path& checkpoint, const std::filesystem::path& dataset,
                            const FeatureOptions& options);

}  // namespace fibertune::eval
