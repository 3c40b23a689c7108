// pi0.5's image preprocessing: aspect-preserving bilinear resize, centred zero padding, [-1, 1].
#include <gtest/gtest.h>

#include "core/error.h"
#include "data/image_transforms.h"

namespace fibertune {
namespace {

TEST(ImageTransforms, Uint8HwcBecomesUnitChw) {
  auto hwc = torch::zeros({2, 3, 3}, torch::kByte);
  hwc.index_put_({0, 1, 2}, 255);
  const auto chw = uint8_hwc_to_unit_chw(hwc);
  ASSERT_EQ(chw.sizes(), torch::IntArrayRef({3, 2, 3}));
  EXPECT_EQ(chw[2][0][1].item<float>(), 1.0f);
  EXPECT_EQ(chw.sum().item<float>(), 1.0f);
  EXPECT_EQ(uint8_hwc_to_unit_chw(torch::zeros({4, 2, 3, 3}, torch::kByte)).sizes(), torch::IntArrayRef({4, 3, 2, 3}));
  EXPECT_THROW(uint8_hwc_to_unit_chw(torch::zeros({2, 3, 3})), Error);
}

TEST(ImageTransforms, HalvingAveragesTwoByTwoBlocksAndPadsCentred) {
  // 4 x 8 -> size 4: ratio = max(8/4, 4/4) = 2, resized to 2 x 4. With align_corners = false,
  // output pixel j samples source coordinate 2j + 0.5: the mean of each 2 x 2 block.
  const auto image = torch::arange(32, torch::kFloat).reshape({1, 4, 8}) / 32.0;
  const auto out = resize_with_pad(image, 4);
  ASSERT_EQ(out.sizes(), torch::IntArrayRef({1, 4, 4}));
  const auto blocks = torch::avg_pool2d(image.unsqueeze(0), 2).squeeze(0);  // [1, 2, 4]
  EXPECT_TRUE(torch::allclose(out.slice(1, 1, 3), blocks, 1e-6, 1e-6)) << out;
  EXPECT_EQ(out.slice(1, 0, 1).abs().sum().item<float>(), 0.0f);  // pad 2 rows: 1 top, 1 bottom
  EXPECT_EQ(out.slice(1, 3, 4).abs().sum().item<float>(), 0.0f);
}

TEST(ImageTransforms, OddPaddingPutsTheExtraRowAtTheBottom) {
  // 3 x 8 -> size 4: ratio 2, new height int(1.5) = 1, so 3 rows of padding: 1 top, 2 bottom.
  const auto out = resize_with_pad(torch::ones({2, 3, 3, 8}), 4);
  ASSERT_EQ(out.sizes(), torch::IntArrayRef({2, 3, 4, 4}));
  const auto row_sums = out.sum({0, 1, 3});
  EXPECT_TRUE(torch::equal(row_sums, torch::tensor({0.0f, 24.0f, 0.0f, 0.0f})));
  // [-1, 1] afterwards: padding is -1.
  EXPECT_EQ(to_signed_unit(out)[0][0][0][0].item<float>(), -1.0f);
}

TEST(ImageTransforms, SquareInputsAtTheTargetSizeAreUntouched) {
  const auto image = torch::rand({3, 8, 8});
  EXPECT_TRUE(resize_with_pad(image, 8).is_same(image));
  // Upscaling keeps [0, 1] (bilinear overshoot is impossible, but the clamp is LeRobot's).
  const auto up = resize_with_pad(torch::rand({3, 2, 4}), 8);
  EXPECT_GE(up.min().item<float>(), 0.0f);
  EXPECT_LE(up.max().item<float>(), 1.0f);
  EXPECT_THROW(resize_with_pad(torch::rand({8, 8}), 4), Error);
  EXPECT_THROW(resize_with_pad(torch::zeros({3, 8, 8}, torch::kByte), 4), Error);
}

// Selects a kernel for one test, and the default again afterwards.
struct KernelScope {
  explicit KernelScope(ImageKernel kernel) { set_image_kernel(kernel); }
  ~KernelScope() { set_image_kernel(ImageKernel::kBest); }
};

// The LibTorch path, the reference for the fused one.
torch::Tensor reference(const torch::Tensor& images, int64_t size) {
  return to_signed_unit(resize_with_pad(uint8_hwc_to_unit_chw(images), size));
}

float max_difference(const torch::Tensor& a, const torch::Tensor& b) { return (a - b).abs().max().item<float>(); }

TEST(ImageTransforms, FusedPathMatchesTheLibTorchReference) {
  torch::manual_seed(7);
  struct Case {
    int64_t h, w, c, size;
  };
  // Downscales near 1 (the AVX2 shuffle path), a strong one (past its 16-pixel window: the
  // portable path), upscales, non-square in both directions, an unchanged axis, the identity,
  // odd sizes and channel counts other than 3.
  const std::vector<Case> cases = {{256, 256, 3, 224}, {480, 640, 3, 224}, {640, 480, 3, 224}, {100, 60, 3, 224},
                                   {224, 112, 3, 224}, {224, 224, 3, 224}, {3, 5, 3, 8},       {1, 1, 3, 4},
                                   {300, 17, 3, 224},  {37, 91, 1, 50},    {64, 48, 4, 56},    {20, 30, 5, 33},
                                   {230, 250, 3, 224}, {123, 456, 3, 97}};
  // Both implementations: the SIMD one where this CPU has it, and the portable one.
  for (const ImageKernel kernel : {ImageKernel::kBest, ImageKernel::kPortable}) {
    KernelScope scope(kernel);
    for (const auto& k : cases) {
      const auto image = torch::randint(0, 256, {k.h, k.w, k.c}, torch::kByte);
      const auto fast = pi05_image_preprocess(image, k.size);
      const auto want = reference(image, k.size);
      const auto what = ::testing::Message() << k.h << "x" << k.w << "x" << k.c << " -> " << k.size
                                             << (kernel == ImageKernel::kBest ? " (best)" : " (portable)");
      ASSERT_EQ(fast.sizes(), want.sizes()) << what;
      EXPECT_LT(max_difference(fast, want), 1e-5f) << what;
      // The raw-pointer entry point writes the same values.
      std::vector<float> out(static_cast<size_t>(k.c * k.size * k.size));
      preprocess_uint8_hwc(image.data_ptr<uint8_t>(), k.h, k.w, k.c, k.size, out.data());
      EXPECT_TRUE(torch::equal(torch::from_blob(out.data(), fast.sizes(), torch::kFloat), fast)) << what;
    }
  }
  if (!image_kernel_has_simd()) GTEST_SKIP() << "this CPU has no AVX2: only the portable kernel was tested";
}

TEST(ImageTransforms, FusedPathKeepsExtremesAndPadding) {
  // All-255 and all-0 images stay exactly 1 and -1 after resizing; the padding is -1.
  auto image = torch::full({2, 64, 128, 3}, 255, torch::kByte);
  image[1].fill_(0);
  const auto out = pi05_image_preprocess(image, 32);  // resized to 16 x 32, 8 rows of pad each side
  ASSERT_EQ(out.sizes(), torch::IntArrayRef({2, 3, 32, 32}));
  EXPECT_EQ(out[0].slice(1, 8, 24).min().item<float>(), 1.0f);
  EXPECT_EQ(out[1].slice(1, 8, 24).max().item<float>(), -1.0f);
  EXPECT_EQ(out.slice(2, 0, 8).max().item<float>(), -1.0f);
  EXPECT_EQ(out.slice(2, 24, 32).max().item<float>(), -1.0f);
}

TEST(ImageTransforms, FusedPathOnLargeStridedBatches) {
  // 24 images of 3 x 224 x 224 floats (14 MB) take the parallel, streaming-store route; the
  // input is a non-contiguous view (every other frame, BGR flipped to RGB).
  torch::manual_seed(11);
  const auto frames = torch::randint(0, 256, {48, 240, 320, 3}, torch::kByte);
  const auto view = frames.slice(0, 0, 48, 2).flip(3);
  const auto fast = pi05_image_preprocess(view, 224);
  ASSERT_EQ(fast.sizes(), torch::IntArrayRef({24, 3, 224, 224}));
  EXPECT_LT(max_difference(fast, reference(view, 224)), 1e-5f);
  {
    KernelScope scope(ImageKernel::kPortable);
    EXPECT_LT(max_difference(pi05_image_preprocess(view, 224), fast), 1e-6f);
  }
  EXPECT_EQ(pi05_image_preprocess(torch::zeros({0, 8, 8, 3}, torch::kByte), 4).sizes(),
            torch::IntArrayRef({0, 3, 4, 4}));
}

TEST(ImageTransforms, FusedPathRejectsBadInput) {
  const auto image = torch::zeros({8, 8, 3}, torch::kByte);
  EXPECT_THROW(pi05_image_preprocess(image.to(torch::kFloat), 4), Error);
  EXPECT_THROW(pi05_image_preprocess(torch::zeros({8, 8}, torch::kByte), 4), Error);
  EXPECT_THROW(pi05_image_preprocess(image, 0), Error);
  EXPECT_THROW(pi05_image_preprocess(image, -3), Error);
  auto wrong = torch::empty({3, 5, 4});
  EXPECT_THROW(pi05_image_preprocess(image, 4, wrong), Error);
  auto right = torch::empty({3, 4, 4});
  pi05_image_preprocess(image, 4, right);
  EXPECT_EQ(right.max().item<float>(), -1.0f);
  EXPECT_THROW(pi05_image_preprocess(torch::zeros({0, 8, 3}, torch::kByte), 4), Error);
  EXPECT_THROW(pi05_image_preprocess(torch::zeros({1000, 1, 3}, torch::kByte), 4), Error);  // 4 x 0
  EXPECT_THROW(pi05_image_preprocess(torch::zeros({8, 8, 0}, torch::kByte), 4), Error);
  try {
    pi05_image_preprocess(image.to(torch::kFloat), 4);
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("expected uint8"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace fibertune
