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
  EXPECT_EQ(uint8_hwc_to_unit_chw(torch::zeros({4, 2, 3, 3}, torch::kByte)).sizes(),
            torch::IntArrayRef({4, 3, 2, 3}));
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

}  // namespace
}  // namespace fibertune
