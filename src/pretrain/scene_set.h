// Labelled renders of the embedded pick-place scene, for pretraining the tiny vision teacher:
// the world the policy will act in, seen with every block colour, every layout, distractors
// and the arm all along the scripted expert's motion, each frame with per-patch class
// fractions from the simulator's segmentation (sim::SceneClass).
//
//   images   [N, 3, S, S] float32 in [-1, 1]   the front camera through the recorder's video
//                                              codec and the training loader's preprocessing
//                                              (pi05_image_preprocess)
//   labels   [N, G * G, C] float32             fraction of each patch's pixels in each class,
//                                              row-major over the G x G patch grid; rows sum to 1
//   color    [N] int64                          palette index of the task block's colour
//   block_xy [N, 2] float32                     the task block's centre on the table, metres
//   distractors [N] int64                       distractor cubes in the scene (other colours)
//
// Scene i has colour palette[i % P], layout sim::kAllLayouts[(i / P) % 3] and distractor
// count distractor_counts[(i / 3P) % size]; its frame is a uniformly drawn control step of the
// expert's episode from derive_seed(seed, ...). So the set is a pure function of its options.
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <functional>
#include <optional>
#include <vector>

#include "io/video/writer.h"
#include "sim/gl_context.h"

namespace fibertune::pretrain {

struct SceneSetOptions {
  int64_t scenes = 4096;
  uint64_t seed = 0;
  int64_t image_size = 64;  // S: the policy's input side
  int64_t grid = 8;         // G: the teacher's patch grid at S
  int render_size = 128;    // the cameras' side, as the recorder writes them
  std::vector<int> distractor_counts = {0, 1, 2};
  // Pass the renders through the recorder's video codec (encode, decode) before
  // preprocessing, so the teacher learns from frames as the datasets hold them: AV1 in
  // yuv420p halves the chroma resolution, and a block a few pixels wide loses most of its
  // colour there. Unset: the raw renders. One encoder thread, so the set stays a pure function
  // of its options.
  std::optional<video::WriterOptions> codec = video::WriterOptions{.threads = 1};
  sim::GlBackend renderer = sim::GlBackend::kOsMesa;
  std::function<void(int64_t done, int64_t total)> progress;
};

struct SceneSet {
  torch::Tensor images, labels, color, block_xy, distractors;
  int64_t num_classes = 0;
  std::vector<std::string> colors;  // palette names, by index
  int64_t size() const { return images.defined() ? images.size(0) : 0; }
  // Rows [begin, end) of every tensor (views).
  SceneSet slice(int64_t begin, int64_t end) const;
};

// Renders options.scenes labelled frames. Throws fibertune::Error when render_size is not a
// multiple of grid or a renderer cannot start.
SceneSet render_scene_set(const SceneSetOptions& options);

}  // namespace fibertune::pretrain
