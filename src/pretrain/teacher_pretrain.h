// Pretraining the tiny vision teacher on the embedded world (paper Section 3.1's premise at toy
// scale: the frozen teacher "has seen the world", every colour included, so that its patch
// tokens carry what task-only fine-tuning may discard).
//
// The model is the radio-tiny architecture (models/radio.h, the same code as C-RADIOv3-L),
// trained from a seeded random initialisation with two linear heads on its patch features
// f [B, T, D] that are dropped after training:
//   scene:    softmax(f A) against the patch's class fractions (soft cross-entropy), and
//   presence: sigmoid(f B) against "class k occupies some pixel of the patch" (binary
//             cross-entropy), so that a block a few pixels wide still decides its patch's
//             colour token,
// summed with equal weight; AdamW with a linear warm-up and cosine decay. The images are the
// loader's camera frames ([-1, 1], the policy's side), mapped to [0, 1] as the Teacher seam
// does (models/teacher.h), so the teacher is trained on exactly what it will encode.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <string>

#include "models/radio.h"
#include "pretrain/scene_set.h"

namespace fibertune::pretrain {

struct TeacherPretrainOptions {
  std::string architecture = "radio-tiny";
  uint64_t init_seed = 0;   // weights and heads
  uint64_t order_seed = 0;  // batch order
  int64_t steps = 4000;
  int64_t batch_size = 64;
  double lr = 1e-3;
  double weight_decay = 0.05;
  int64_t warmup_steps = 100;
  double final_lr_fraction = 0.05;
  // Called every log_every steps with the step and its loss.
  int64_t log_every = 100;
  std::function<void(int64_t step, double loss)> log;
};

// The randomly initialised teacher of `architecture` from `seed` (the untrained reference).
Radio initial_teacher(const std::string& architecture, uint64_t seed);

struct PretrainedTeacher {
  Radio teacher{nullptr};  // frozen: requires_grad off, eval mode
  double final_loss = 0;   // mean training loss over the last log_every steps
  // On `held_out`: the scene head's argmax equals the patch's majority class, over all
  // patches; and over the patches a block shows in, the colour it ranks first is the block's.
  double patch_accuracy = 0;
  double block_patch_accuracy = 0;
  int64_t block_patches = 0;
};

// Trains a teacher on `train`; scores its heads on `held_out`.
PretrainedTeacher pretrain_teacher(const SceneSet& train, const SceneSet& held_out,
                                   const TeacherPretrainOptions& options);

// What a linear read-out of the teacher's tokens recovers on held-out scenes without
// distractors (with one, nothing in the image says which block the task names).
struct TeacherProbe {
  double color_accuracy = 0;      // ridge classifier from the tokens' max over positions [N, D], cross-fit
  double color_chance = 0;        // its majority-class rate
  double position_rmse_cm = 0;    // ridge regression of the block's (x, y) from the flattened tokens, cross-fit
  double position_spread_cm = 0;  // RMSE of predicting the mean position (the scale to beat)
  int64_t scenes = 0;
};

// Probes `teacher` on `scenes` with `folds` contiguous cross-fit folds.
TeacherProbe probe_teacher(Radio& teacher, const SceneSet& scenes, int64_t folds = 4);

// Teacher features of `scenes` [N, T, D] (batched, no gradients).
torch::Tensor teacher_features(Radio& teacher, const torch::Tensor& images);

// Writes the teacher in the Hugging Face layout (`radio_model.model.*`,
// `radio_model.input_conditioner.*`), which models/radio.h's load_radio reads, atomically.
void save_teacher(Radio& teacher, const std::filesystem::path& path,
                  const std::map<std::string, std::string>& metadata = {});

}  // namespace fibertune::pretrain
