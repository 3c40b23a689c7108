#include "data/augment.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include "core/error.h"
#include "core/rng.h"

namespace fibertune {
namespace {

namespace F = torch::nn::functional;

constexpr double kPi = 3.14159265358979323846;
// ref: openpi preprocessing_pytorch.py: `if torch.abs(angle) > 0.1` (degrees).
constexpr double kMinRotationDeg = 0.1;

// A small generator over one image's seed: every draw is taken, in a fixed order, whether or
// not the camera uses it, so the colour factors of a seed do not depend on the camera type.
class Draws {
 public:
  explicit Draws(uint64_t seed) : rng_(seed) {}
  double unit() { return rng_.uniform(); }
  double uniform(double lo, double hi) { return rng_.uniform(lo, hi); }
  // Uniform integer in [0, n].
  int64_t integer(int64_t n) { return std::min(n, static_cast<int64_t>(unit() * static_cast<double>(n + 1))); }

 private:
  SplitMix64 rng_;
};

void check_options(const AugmentOptions& o) {
  check(o.crop_scale > 0 && o.crop_scale <= 1, "augment: crop_scale must be in (0, 1], got ", o.crop_scale);
  check(o.max_rotation_deg >= 0 && o.max_rotation_deg <= 180, "augment: max_rotation_deg must be in [0, 180], got ",
        o.max_rotation_deg);
  check(o.brightness >= 0 && o.brightness <= 1, "augment: brightness must be in [0, 1], got ", o.brightness);
  check(o.contrast >= 0 && o.contrast <= 1, "augment: contrast must be in [0, 1], got ", o.contrast);
  check(o.saturation >= 0 && o.saturation <= 1, "augment: saturation must be in [0, 1], got ", o.saturation);
}

void check_image(const torch::Tensor& image, const char* what) {
  check(image.defined() && image.dim() == 3 && image.is_floating_point(), what,
        ": expected a float [C, H, W] image in [-1, 1], got ",
        image.defined() ? image.toString() : std::string("an undefined tensor"), " ",
        image.defined() ? image.sizes() : torch::IntArrayRef{});
}

// ref: openpi: brightness, then contrast about the image mean, then saturation about the
// per-pixel channel mean, then the clamp; x in [0, 1], the result in [-1, 1].
// `x` is in [-1, 1] when `signed_input` (mapped to [0, 1] on the fly: one image-sized tensor
// fewer), else in [0, 1].
torch::Tensor colour_jitter(const torch::Tensor& x, const AugmentParams& p, bool signed_input) {
  if (x.scalar_type() != torch::kFloat || !x.device().is_cpu()) {  // the literal transcription
    auto y = (signed_input ? x.div(2.0).add_(0.5) : x) * p.brightness;
    const auto mean = y.mean();
    y = (y - mean) * p.contrast + mean;
    const auto gray = y.mean(0, /*keepdim=*/true);
    y = gray + (y - gray) * p.saturation;
    return y.clamp_(0.0, 1.0).mul_(2.0).sub_(1.0);
  }
  // The same in two passes over the pixels, without a temporary per step (each fresh image-sized
  // tensor costs page faults that dwarf the arithmetic): the contrast mean of the brightened
  // image is the brightness times the mean of the image.
  const auto in = x.contiguous();
  const int64_t channels = in.size(0), pixels = in.size(1) * in.size(2);
  const float* src = in.data_ptr<float>();
  // unit(v) = v * scale + offset: the identity, or [-1, 1] -> [0, 1].
  const float scale = signed_input ? 0.5f : 1.0f, offset = signed_input ? 0.5f : 0.0f;
  double sum = 0;
  for (int64_t i = 0; i < channels * pixels; ++i) sum += src[i] * scale + offset;
  // Brightness folded in: b * unit(v) = v * bs + bo.
  const auto b = static_cast<float>(p.brightness), c = static_cast<float>(p.contrast),
             s = static_cast<float>(p.saturation);
  const float bs = b * scale, bo = b * offset;
  const float m = b * static_cast<float>(sum / static_cast<double>(channels * pixels));
  auto out = torch::empty_like(in);
  float* dst = out.data_ptr<float>();
  const float inv_channels = 1.0f / static_cast<float>(channels);
  for (int64_t i = 0; i < pixels; ++i) {
    float gray = 0;
    for (int64_t ch = 0; ch < channels; ++ch) gray += (src[ch * pixels + i] * bs + bo - m) * c + m;
    gray *= inv_channels;
    for (int64_t ch = 0; ch < channels; ++ch) {
      const float y = (src[ch * pixels + i] * bs + bo - m) * c + m;
      dst[ch * pixels + i] = std::min(std::max(gray + (y - gray) * s, 0.0f), 1.0f) * 2.0f - 1.0f;
    }
  }
  return out;
}

}  // namespace

bool is_wrist_camera(std::string_view camera_key) {
  return camera_key.find("wrist") != std::string_view::npos;  // ref: openpi model.py `"wrist" not in key`
}

uint64_t augment_seed(uint64_t run_seed, uint64_t epoch, uint64_t sample_index, uint64_t camera) {
  uint64_t h = SplitMix64(run_seed).next();
  for (const uint64_t part : {epoch, sample_index, camera}) h = SplitMix64(h ^ part).next();
  return h;
}

AugmentParams draw_augment_params(uint64_t seed, int64_t height, int64_t width, bool wrist, const AugmentOptions& o) {
  check_options(o);
  check(height > 0 && width > 0, "augment: image size must be positive, got ", height, " x ", width);
  Draws draws(seed);
  AugmentParams p;
  // ref: openpi preprocessing_pytorch.py: crop_height = int(height * 0.95), offsets
  // randint(0, max + 1), crop only when both margins are positive.
  p.crop_height = static_cast<int64_t>(static_cast<double>(height) * o.crop_scale);
  p.crop_width = static_cast<int64_t>(static_cast<double>(width) * o.crop_scale);
  const int64_t max_top = height - p.crop_height, max_left = width - p.crop_width;
  const int64_t top = draws.integer(std::max<int64_t>(max_top, 0));
  const int64_t left = draws.integer(std::max<int64_t>(max_left, 0));
  const double angle = draws.uniform(-o.max_rotation_deg, o.max_rotation_deg);
  p.brightness = draws.uniform(1 - o.brightness, 1 + o.brightness);
  p.contrast = draws.uniform(1 - o.contrast, 1 + o.contrast);
  p.saturation = draws.uniform(1 - o.saturation, 1 + o.saturation);
  if (wrist) {  // ref: openpi: geometric augmentation only `if "wrist" not in key`
    p.crop_height = height;
    p.crop_width = width;
    return p;
  }
  if (max_top > 0 && max_left > 0 && p.crop_height > 0 && p.crop_width > 0) {
    p.cropped = true;
    p.crop_top = top;
    p.crop_left = left;
  } else {
    p.crop_height = height;
    p.crop_width = width;
  }
  p.angle_deg = angle;
  p.rotated = std::abs(angle) > kMinRotationDeg;
  return p;
}

torch::Tensor apply_augment(const torch::Tensor& image, const AugmentParams& p) {
  check_image(image, "augment");
  const int64_t height = image.size(1), width = image.size(2);
  if (!p.cropped && !p.rotated) return colour_jitter(image, p, /*signed_input=*/true);
  // openpi warps in [0, 1], so what rotates in from outside is 0 there, -1 in the end.
  auto x = image.div(2.0).add_(0.5);
  if (p.cropped) {
    check(p.crop_top >= 0 && p.crop_left >= 0 && p.crop_height > 0 && p.crop_width > 0 &&
              p.crop_top + p.crop_height <= height && p.crop_left + p.crop_width <= width,
          "augment: crop ", p.crop_height, " x ", p.crop_width, " at (", p.crop_top, ", ", p.crop_left,
          ") does not fit a ", height, " x ", width, " image");
    x = x.slice(1, p.crop_top, p.crop_top + p.crop_height).slice(2, p.crop_left, p.crop_left + p.crop_width);
    // ref: openpi: interpolate(size=(height, width), mode="bilinear", align_corners=False)
    x = F::interpolate(x.unsqueeze(0), F::InterpolateFuncOptions()
                                           .size(std::vector<int64_t>{height, width})
                                           .mode(torch::kBilinear)
                                           .align_corners(false))
            .squeeze(0);
  }
  if (p.rotated) {
    // ref: openpi: the rotation matrix applied to a linspace(-1, 1) grid, computed in float32.
    const auto options = torch::TensorOptions().dtype(x.scalar_type());
    const auto radians = torch::tensor(static_cast<float>(p.angle_deg), options) * static_cast<float>(kPi) / 180.0;
    const auto c = torch::cos(radians), s = torch::sin(radians);
    const auto gx = torch::linspace(-1, 1, width, options).unsqueeze(0).expand({height, width});
    const auto gy = torch::linspace(-1, 1, height, options).unsqueeze(1).expand({height, width});
    const auto grid = torch::stack({gx * c - gy * s, gx * s + gy * c}, -1).unsqueeze(0);  // [1, H, W, 2]
    x = F::grid_sample(
            x.unsqueeze(0), grid,
            F::GridSampleFuncOptions().mode(torch::kBilinear).padding_mode(torch::kZeros).align_corners(false))
            .squeeze(0);
  }
  return colour_jitter(x, p, /*signed_input=*/false);
}

torch::Tensor augment_image(const torch::Tensor& image, uint64_t seed, bool wrist, const AugmentOptions& options) {
  if (!options.enabled) return image;
  check_image(image, "augment");
  return apply_augment(image, draw_augment_params(seed, image.size(1), image.size(2), wrist, options));
}

torch::Tensor augment_images(const torch::Tensor& images, std::span<const uint64_t> seeds, bool wrist,
                             const AugmentOptions& options) {
  check(images.defined() && images.dim() == 4, "augment: expected float images [B, C, H, W], got ",
        images.defined() ? images.sizes() : torch::IntArrayRef{});
  check(static_cast<int64_t>(seeds.size()) == images.size(0), "augment: ", seeds.size(), " seeds for ", images.size(0),
        " images");
  if (!options.enabled) return images;
  std::vector<torch::Tensor> out;
  out.reserve(seeds.size());
  for (int64_t i = 0; i < images.size(0); ++i)
    out.push_back(augment_image(images[i], seeds[static_cast<size_t>(i)], wrist, options));
  return torch::stack(out);
}

}  // namespace fibertune
