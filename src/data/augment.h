// openpi's training-time image augmentation for pi0 / pi0.5, off by default (LeRobot does not
// augment).
//
// ref: openpi src/openpi/models_pytorch/preprocessing_pytorch.py preprocess_observation_pytorch
// (train=True), which this follows operation by operation; openpi's JAX path (models/model.py
// preprocess_observation) builds the same chain from augmax: RandomCrop(0.95 W, 0.95 H),
// Resize(W, H), Rotate((-5, 5)) for cameras whose key does not contain "wrist", then
// ColorJitter(brightness=0.3, contrast=0.4, saturation=0.5) for all cameras. On a
// [C, H, W] image in [-1, 1] (after resize-with-pad), mapped to [0, 1]:
//   non-wrist cameras only:
//   1. crop int(0.95 H) x int(0.95 W) at a uniformly drawn offset (when both margins are > 0),
//   2. resize back to H x W, bilinear, align_corners = false,
//   3. rotate by an angle drawn uniformly in [-5, 5] degrees, skipped when |angle| <= 0.1:
//      grid_sample (bilinear, zero padding, align_corners = false) at the grid
//      (x cos - y sin, x sin + y cos) with x, y = linspace(-1, 1) over the columns / rows;
//   all cameras:
//   4. brightness: x * b, b uniform in [1 - 0.3, 1 + 0.3],
//   5. contrast: (x - m) * c + m, m the mean over all channels and pixels, c in [0.6, 1.4],
//   6. saturation: g + (x - g) * s, g the per-pixel mean over channels, s in [0.5, 1.5],
//   7. clamp to [0, 1]; back to [-1, 1].
// Where the two openpi paths differ we take the PyTorch one: augmax's ColorJitter works in HSV,
// also jitters hue, applies with probability 0.5 and in a shuffled order. openpi's PyTorch path
// draws one crop, angle and factor per batch; here every image draws its own from its seed,
// as the JAX path does (one key per sample), so an augmented sample does not depend on the
// batch it lands in.
//
// Every draw comes from a per-image uint64_t seed (augment_seed derives one from the run seed,
// epoch, sample index and camera), so the result is a pure function of (image, seed, options):
// reproducible across runs, thread counts and resumption, independent of LibTorch's generator.
#pragma once

#include <cstdint>
#include <span>
#include <string_view>

#include <torch/torch.h>

namespace fibertune {

struct AugmentOptions {
  bool enabled = false;           // TOML data.augment.enabled: apply openpi's augmentation
  double crop_scale = 0.95;       // data.augment.crop_scale: crop side / image side (non-wrist)
  double max_rotation_deg = 5.0;  // data.augment.max_rotation_deg: angle drawn in [-x, x] (non-wrist)
  double brightness = 0.3;        // data.augment.brightness: factor in [1 - x, 1 + x]
  double contrast = 0.4;          // data.augment.contrast: factor in [1 - x, 1 + x]
  double saturation = 0.5;        // data.augment.saturation: factor in [1 - x, 1 + x]
};

// What one image's seed drew. Geometric fields stay at their identity values for wrist cameras.
struct AugmentParams {
  bool cropped = false;  // false when a margin is 0 (openpi then skips the crop)
  int64_t crop_top = 0, crop_left = 0, crop_height = 0, crop_width = 0;
  double angle_deg = 0;  // drawn for non-wrist cameras
  bool rotated = false;  // |angle_deg| > 0.1, openpi's threshold
  double brightness = 1, contrast = 1, saturation = 1;
};

// openpi's test for a wrist camera: the camera key contains "wrist".
bool is_wrist_camera(std::string_view camera_key);

// A per-image seed from the run seed, epoch, sample index and camera index (SplitMix64
// mixing of each in turn), so that every image of every epoch draws independently.
uint64_t augment_seed(uint64_t run_seed, uint64_t epoch, uint64_t sample_index, uint64_t camera);

// The draws for an image of height x width from `seed`. Throws fibertune::Error for a
// non-positive size or options outside their ranges (crop_scale in (0, 1], the rest >= 0,
// brightness / contrast / saturation <= 1).
AugmentParams draw_augment_params(uint64_t seed, int64_t height, int64_t width, bool wrist,
                                  const AugmentOptions& options);

// The augmentation with these draws on a float [C, H, W] image in [-1, 1] (the other options
// fields are not consulted). Throws fibertune::Error for another rank or a non-float image.
torch::Tensor apply_augment(const torch::Tensor& image, const AugmentParams& params);

// One image, [C, H, W] float in [-1, 1] -> the same shape. Returns `image` itself when
// options.enabled is false. Errors as draw_augment_params and apply_augment.
torch::Tensor augment_image(const torch::Tensor& image, uint64_t seed, bool wrist, const AugmentOptions& options);

// A batch [B, C, H, W] with one seed per image; errors as above, and when seeds.size() != B.
torch::Tensor augment_images(const torch::Tensor& images, std::span<const uint64_t> seeds, bool wrist,
                             const AugmentOptions& options);

}  // namespace fibertune
