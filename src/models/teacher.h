// The Teacher seam (DESIGN.md): a frozen visual encoder whose patch features the FiberTune
// alignment term pulls the probe-filtered residual towards (paper Eq. 6; C-RADIOv3-L).
//
//   encode(images [B, 3, S, S] in [-1, 1]) -> [B, T_t, d_t], no gradients
//
// The input is the loader's camera image as the policy sees it (resized with padding to the
// policy's S and mapped to [-1, 1]); the teacher maps it to its own input convention (RADIO:
// [0, 1], resized to its resolution, CLIP mean/std inside the model). Pairing T_t with the
// student's T (identity or bilinear resampling of the grid) is objective/token_pairing.h's job.
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>

namespace fibertune {

// Construction settings (TOML keys `teacher.*`).
struct TeacherOptions {
  // teacher.name: a named RADIO variant ("radio-l", "radio-tiny").
  std::string name = "radio-tiny";
  // teacher.weights: the RADIO safetensors (a file, or a sharded checkpoint's index); empty:
  // random initialisation from teacher.init_seed, which makes a meaningless teacher and is
  // only for tests and plumbing checks (make_teacher logs a warning).
  std::filesystem::path weights;
  uint64_t init_seed = 0;
  // teacher.image_size: the side the teacher sees (a multiple of its patch size); 0: the
  // policy's image size rounded down to a multiple of the patch size.
  int64_t image_size = 0;
  // teacher.dtype: "float32", or "bfloat16" (CUDA).
  std::string dtype = "float32";
};

class Teacher {
 public:
  virtual ~Teacher() = default;
  virtual std::string name() const = 0;
  virtual int64_t dim() const = 0;  // d_t
  // The side the teacher encodes at (teacher.image_size, or the policy's rounded down).
  virtual int64_t resolution() const = 0;
  // T_t of encode() for [B, 3, image_size, image_size] inputs (a square grid). Every input is
  // resized to resolution() first, so this is (resolution() / patch)^2 for any positive size.
  // Throws fibertune::Error for image_size < 1.
  virtual int64_t tokens(int64_t image_size) const = 0;
  // images [B, 3, S, S] float in [-1, 1] on the teacher's device -> [B, T_t, d_t] float32,
  // computed without grad in eval mode. RADIO: (x + 1) / 2, then, when S != resolution(),
  // bilinear resizing (align_corners false, antialiased when downscaling) in float32, then
  // Radio::encode. Throws fibertune::Error naming the tensor on a bad shape, dtype or device.
  virtual torch::Tensor encode(const torch::Tensor& images) = 0;
  virtual void to(const torch::Device& device) = 0;
};

// A frozen RADIO teacher from options (weights loaded by models/radio.h's loader; without
// weights, seeded from init_seed like make_policy, with a logged warning), in eval mode with
// requires_grad off, on the CPU. Throws fibertune::Error for an unknown name or dtype, an image
// size that is not a positive multiple of the patch size (or a policy_image_size below the
// patch when teacher.image_size is 0), or weights that do not fit.
std::unique_ptr<Teacher> make_teacher(const TeacherOptions& options, int64_t policy_image_size);

}  // namespace fibertune
