// openpi's training augmentation: off by default, a pure function of (image, seed, options),
// jitter factors in openpi's ranges, and the crop / rotation geometry against closed forms.
#include <gtest/gtest.h>

#include <cmath>
#include <set>
#include <vector>

#include "core/error.h"
#include "data/augment.h"

namespace fibertune {
namespace {

AugmentOptions on() {
  AugmentOptions o;
  o.enabled = true;
  return o;
}

// Only the geometric part: the colour factors are all exactly 1.
AugmentOptions geometry_only(double crop_scale, double max_rotation_deg) {
  AugmentOptions o = on();
  o.crop_scale = crop_scale;
  o.max_rotation_deg = max_rotation_deg;
  o.brightness = o.contrast = o.saturation = 0;
  return o;
}

// Channel 0 ramps with the column, channel 1 with the row, channel 2 is flat; in [-1, 1].
// Bilinear interpolation reproduces a linear function exactly, so a warp of this image can be
// checked pixel by pixel against where it samples.
torch::Tensor ramps(int64_t h, int64_t w) {
  const auto u = torch::arange(w, torch::kFloat).div(w - 1).expand({h, w});
  const auto v = torch::arange(h, torch::kFloat).div(h - 1).unsqueeze(1).expand({h, w});
  return torch::stack({u, v, torch::full({h, w}, 0.5f)}).mul(2).sub(1);
}

TEST(Augment, OffByDefaultAndThenTheIdentity) {
  const auto image = torch::rand({3, 16, 16}) * 2 - 1;
  EXPECT_FALSE(AugmentOptions{}.enabled);
  EXPECT_TRUE(augment_image(image, 123, false, {}).is_same(image));
  const auto batch = torch::rand({2, 3, 8, 8});
  const std::vector<uint64_t> seeds = {1, 2};
  EXPECT_TRUE(augment_images(batch, seeds, false, {}).is_same(batch));
}

TEST(Augment, DeterministicFromTheSeed) {
  const auto image = torch::rand({3, 32, 40}) * 2 - 1;
  const auto a = augment_image(image, 42, false, on());
  const auto b = augment_image(image, 42, false, on());
  const auto c = augment_image(image, 43, false, on());
  EXPECT_TRUE(torch::equal(a, b));
  EXPECT_FALSE(torch::equal(a, c));
  EXPECT_FALSE(torch::equal(a, image));
  // LibTorch's global generator plays no part.
  torch::manual_seed(1);
  const auto d = augment_image(image, 42, false, on());
  torch::manual_seed(2);
  EXPECT_TRUE(torch::equal(d, augment_image(image, 42, false, on())));
  // A batch is the images one by one with their own seeds.
  const std::vector<uint64_t> seeds = {42, 43};
  const auto batch = augment_images(torch::stack({image, image}), seeds, false, on());
  EXPECT_TRUE(torch::equal(batch[0], a));
  EXPECT_TRUE(torch::equal(batch[1], c));
  EXPECT_LE(batch.max().item<float>(), 1.0f);
  EXPECT_GE(batch.min().item<float>(), -1.0f);
}

TEST(Augment, SeedsDifferPerRunEpochSampleAndCamera) {
  std::set<uint64_t> seen;
  for (uint64_t run : {0, 1})
    for (uint64_t epoch : {0, 1, 2})
      for (uint64_t index = 0; index < 50; ++index)
        for (uint64_t camera : {0, 1}) seen.insert(augment_seed(run, epoch, index, camera));
  EXPECT_EQ(seen.size(), 2u * 3 * 50 * 2);
  EXPECT_EQ(augment_seed(7, 1, 2, 3), augment_seed(7, 1, 2, 3));
  EXPECT_TRUE(is_wrist_camera("observation.images.left_wrist_0_rgb"));
  EXPECT_FALSE(is_wrist_camera("observation.images.base_0_rgb"));
}

TEST(Augment, DrawsCoverOpenpisRanges) {
  // ref: openpi preprocessing_pytorch.py: brightness 0.7-1.3, contrast 0.6-1.4, saturation
  // 0.5-1.5, angle -5..5 degrees, crop offsets 0..(224 - int(224 * 0.95)) = 0..12.
  constexpr int kN = 4000;
  std::vector<double> b, c, s;
  std::vector<int> tops(13, 0);
  int rotated = 0;
  double min_angle = 1e9, max_angle = -1e9;
  for (int i = 0; i < kN; ++i) {
    const auto p = draw_augment_params(augment_seed(5, 0, static_cast<uint64_t>(i), 0), 224, 224, false, on());
    b.push_back(p.brightness);
    c.push_back(p.contrast);
    s.push_back(p.saturation);
    ASSERT_TRUE(p.cropped);
    ASSERT_EQ(p.crop_height, 212);
    ASSERT_EQ(p.crop_width, 212);
    ASSERT_GE(p.crop_top, 0);
    ASSERT_LE(p.crop_top, 12);
    ASSERT_GE(p.crop_left, 0);
    ASSERT_LE(p.crop_left, 12);
    ++tops[static_cast<size_t>(p.crop_top)];
    min_angle = std::min(min_angle, p.angle_deg);
    max_angle = std::max(max_angle, p.angle_deg);
    rotated += p.rotated;
    EXPECT_EQ(p.rotated, std::abs(p.angle_deg) > 0.1);
  }
  const auto check_uniform = [&](const std::vector<double>& x, double lo, double hi, const char* name) {
    double mean = 0, var = 0, lo_seen = 1e9, hi_seen = -1e9;
    for (double v : x) {
      mean += v / kN;
      lo_seen = std::min(lo_seen, v);
      hi_seen = std::max(hi_seen, v);
    }
    for (double v : x) var += (v - mean) * (v - mean) / kN;
    EXPECT_GE(lo_seen, lo) << name;
    EXPECT_LT(hi_seen, hi) << name;
    EXPECT_LT(lo_seen, lo + 0.01 * (hi - lo)) << name;
    EXPECT_GT(hi_seen, hi - 0.01 * (hi - lo)) << name;
    // A uniform's mean and variance; 4000 draws put the mean within ~0.5% of the width.
    EXPECT_NEAR(mean, (lo + hi) / 2, 0.02 * (hi - lo)) << name;
    EXPECT_NEAR(var, (hi - lo) * (hi - lo) / 12, 0.1 * (hi - lo) * (hi - lo) / 12) << name;
  };
  check_uniform(b, 0.7, 1.3, "brightness");
  check_uniform(c, 0.6, 1.4, "contrast");
  check_uniform(s, 0.5, 1.5, "saturation");
  // The factors are drawn independently of each other.
  double cov = 0;
  for (int i = 0; i < kN; ++i) cov += (b[i] - 1.0) * (c[i] - 1.0) / kN;
  EXPECT_LT(std::abs(cov / std::sqrt(0.36 / 12 * 0.64 / 12)), 0.06);  // correlation, ~4 sigma
  EXPECT_GE(min_angle, -5.0);
  EXPECT_LT(max_angle, 5.0);
  EXPECT_LT(min_angle, -4.9);
  EXPECT_GT(max_angle, 4.9);
  EXPECT_NEAR(static_cast<double>(rotated) / kN, 0.98, 0.01);  // |angle| <= 0.1 skips: 2%
  for (int count : tops) EXPECT_NEAR(count, kN / 13.0, 0.3 * kN / 13.0);
}

TEST(Augment, WristCamerasGetColourOnly) {
  const auto p = draw_augment_params(99, 224, 224, true, on());
  const auto q = draw_augment_params(99, 224, 224, false, on());
  EXPECT_FALSE(p.cropped);
  EXPECT_FALSE(p.rotated);
  EXPECT_EQ(p.brightness, q.brightness);
  EXPECT_EQ(p.contrast, q.contrast);
  EXPECT_EQ(p.saturation, q.saturation);
  const auto image = ramps(24, 32);
  const auto out = augment_image(image, 99, true, geometry_only(0.95, 5));
  EXPECT_LT((out - image).abs().max().item<float>(), 1e-6f);
}

TEST(Augment, ColourJitterFollowsItsFormulas) {
  torch::manual_seed(3);
  const auto image = torch::rand({3, 8, 8}) * 0.6 + 0.2;  // [0.2, 0.8]: no clamping below
  const auto signed_image = image * 2 - 1;
  const auto unit = [](const torch::Tensor& x) { return (x + 1) / 2; };
  AugmentParams p;
  p.brightness = 1.2;
  EXPECT_LT((unit(apply_augment(signed_image, p)) - image * 1.2).abs().max().item<float>(), 1e-6f);
  p = {};
  p.contrast = 0.5;  // halfway to the image mean
  const auto mean = image.mean();
  EXPECT_LT((unit(apply_augment(signed_image, p)) - ((image - mean) * 0.5 + mean)).abs().max().item<float>(), 1e-6f);
  p = {};
  p.saturation = 0;  // grey: every channel becomes the channel mean
  const auto grey = unit(apply_augment(signed_image, p));
  EXPECT_LT((grey - image.mean(0, true).expand_as(image)).abs().max().item<float>(), 1e-6f);
  p = {};
  p.brightness = 6;  // every pixel past white (>= 1.2): clamped to 1
  EXPECT_EQ(apply_augment(signed_image, p).min().item<float>(), 1.0f);
  // All three at once, against openpi's operations transcribed literally (also what a double
  // image gets).
  p = {};
  p.brightness = 1.25;
  p.contrast = 1.3;
  p.saturation = 1.4;
  const auto wide = torch::rand({3, 16, 12});  // [0, 1]: some pixels clamp
  auto want = wide * p.brightness;
  want = (want - want.mean()) * p.contrast + want.mean();
  const auto g = want.mean(0, true);
  want = (g + (want - g) * p.saturation).clamp(0, 1) * 2 - 1;
  EXPECT_LT((apply_augment(wide * 2 - 1, p) - want).abs().max().item<float>(), 1e-5f);
  const auto as_double = apply_augment((wide * 2 - 1).to(torch::kDouble), p);
  EXPECT_EQ(as_double.scalar_type(), torch::kDouble);
  EXPECT_LT((as_double.to(torch::kFloat) - want).abs().max().item<float>(), 1e-5f);
}

TEST(Augment, CropThenResizeSamplesTheCropWindow) {
  const int64_t h = 48, w = 64;
  const auto options = geometry_only(0.75, 0);
  const auto image = ramps(h, w);
  for (uint64_t seed : {1, 2, 3}) {
    const auto p = draw_augment_params(seed, h, w, false, options);
    ASSERT_TRUE(p.cropped);
    ASSERT_FALSE(p.rotated);
    ASSERT_EQ(p.crop_height, 36);
    ASSERT_EQ(p.crop_width, 48);
    const auto out = (augment_image(image, seed, false, options) + 1) / 2;
    // Output column j samples crop column (j + 0.5) * 48 / 64 - 0.5 (align_corners = false),
    // i.e. source column crop_left + that; the ramp returns the column / (w - 1).
    auto acc = out.accessor<float, 3>();
    float worst = 0;
    for (int64_t i = 0; i < h; ++i)
      for (int64_t j = 1; j < w - 1; ++j) {
        const double sx = (j + 0.5) * 48.0 / 64.0 - 0.5, sy = (i + 0.5) * 36.0 / 48.0 - 0.5;
        if (sx < 0 || sy < 0 || sx > 47 || sy > 35) continue;
        worst = std::max(worst, static_cast<float>(std::abs(acc[0][i][j] - (p.crop_left + sx) / (w - 1))));
        worst = std::max(worst, static_cast<float>(std::abs(acc[1][i][j] - (p.crop_top + sy) / (h - 1))));
      }
    EXPECT_LT(worst, 1e-5f) << "seed " << seed << " crop at " << p.crop_top << ", " << p.crop_left;
  }
}

TEST(Augment, RotationSamplesTheRotatedGrid) {
  const int64_t h = 40, w = 56;
  const auto options = geometry_only(1.0, 5);  // crop_scale 1: no margin, no crop
  const auto image = ramps(h, w);
  int checked = 0;
  for (uint64_t seed = 0; seed < 4; ++seed) {
    const auto p = draw_augment_params(seed, h, w, false, options);
    ASSERT_FALSE(p.cropped);
    if (!p.rotated) continue;
    const auto out = (augment_image(image, seed, false, options) + 1) / 2;
    auto acc = out.accessor<float, 3>();
    const double a = p.angle_deg * 3.14159265358979323846 / 180, c = std::cos(a), s = std::sin(a);
    float worst = 0;
    for (int64_t i = 0; i < h; ++i)
      for (int64_t j = 0; j < w; ++j) {
        // openpi's grid: x, y = linspace(-1, 1); rotated; unnormalised with align_corners = false.
        const double x = -1 + 2.0 * j / (w - 1), y = -1 + 2.0 * i / (h - 1);
        const double u = ((x * c - y * s + 1) * w - 1) / 2, v = ((x * s + y * c + 1) * h - 1) / 2;
        if (u < 0.5 || v < 0.5 || u > w - 1.5 || v > h - 1.5) continue;  // all four taps inside
        worst = std::max(worst, static_cast<float>(std::abs(acc[0][i][j] - u / (w - 1))));
        worst = std::max(worst, static_cast<float>(std::abs(acc[1][i][j] - v / (h - 1))));
        ++checked;
      }
    EXPECT_LT(worst, 1e-4f) << "seed " << seed << " angle " << p.angle_deg;
    // Corners rotate out of the picture and are zero-padded (0 in [0, 1]) on some side.
    EXPECT_TRUE(acc[2][0][0] < 0.5f || acc[2][0][w - 1] < 0.5f || acc[2][h - 1][0] < 0.5f) << p.angle_deg;
  }
  EXPECT_GT(checked, 1000);
}

TEST(Augment, RejectsBadInput) {
  AugmentOptions o = on();
  o.crop_scale = 0;
  EXPECT_THROW(draw_augment_params(1, 8, 8, false, o), Error);
  o = on();
  o.brightness = 1.5;
  EXPECT_THROW(draw_augment_params(1, 8, 8, false, o), Error);
  EXPECT_THROW(draw_augment_params(1, 0, 8, false, on()), Error);
  EXPECT_THROW(augment_image(torch::rand({8, 8}), 1, false, on()), Error);
  EXPECT_THROW(augment_image(torch::zeros({3, 8, 8}, torch::kByte), 1, false, on()), Error);
  const std::vector<uint64_t> one = {1};
  EXPECT_THROW(augment_images(torch::rand({2, 3, 8, 8}), one, false, on()), Error);
  AugmentParams p;
  p.cropped = true;
  p.crop_top = 4;
  p.crop_height = p.crop_width = 8;
  EXPECT_THROW(apply_augment(torch::rand({3, 8, 8}), p), Error);
}

}  // namespace
}  // namespace fibertune
