// The Teacher seam over RADIO (models/teacher.h, radio_teacher.cpp) at test size: output shape
// and grad-freedom, equality with Radio::encode((x + 1) / 2) at the teacher's resolution, the
// resize path against PyTorch's F.interpolate (tests/fixtures/models/make_teacher_resize.py),
// tokens(), seeded random teachers and construction / input errors.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <filesystem>
#include <functional>
#include <string>

#include "core/error.h"
#include "models/radio.h"
#include "models/teacher.h"
#include "nn/tensor_file.h"
#include "support/test_support.h"

namespace fibertune {
namespace {

using testing::error_of;

const std::filesystem::path kFixtures = std::filesystem::path(FIBERTUNE_TEST_DATA_DIR) / "models";
const auto kRadioWeights = kFixtures / "radio_tiny.safetensors";

TeacherOptions tiny_teacher(int64_t image_size = 0) {
  TeacherOptions o;
  o.name = "radio-tiny";
  o.weights = kRadioWeights;
  o.image_size = image_size;
  return o;
}

// max |a - b| / max |b|.
double max_rel(const torch::Tensor& a, const torch::Tensor& b) {
  return (a.to(torch::kDouble) - b.to(torch::kDouble)).abs().max().item<double>() /
         std::max(b.to(torch::kDouble).abs().max().item<double>(), 1e-30);
}

TEST(TeacherSeam, EncodesAtItsResolutionWithoutGrad) {
  auto teacher = make_teacher(tiny_teacher(), 64);
  EXPECT_EQ(teacher->name(), "radio-tiny");
  EXPECT_EQ(teacher->dim(), 32);
  EXPECT_EQ(teacher->resolution(), 64);
  const auto x = (torch::rand({2, 3, 64, 64}) * 2 - 1).requires_grad_(true);
  const auto z = teacher->encode(x);
  EXPECT_EQ(z.sizes(), torch::IntArrayRef({2, teacher->tokens(64), 32}));
  EXPECT_EQ(teacher->tokens(64), 64);  // (64 / 8)^2
  EXPECT_EQ(z.scalar_type(), torch::kFloat);
  EXPECT_FALSE(z.requires_grad());
  // No resize at its own resolution: exactly RADIO on the [0, 1] image.
  Radio radio = load_radio(kRadioWeights, radio_options("radio-tiny"));
  EXPECT_TRUE(torch::equal(z, radio->encode((x.detach() + 1) / 2)));
}

TEST(TeacherSeam, ResizesLikeInterpolateAntialiasedWhenDownscaling) {
  const auto ref = load_tensors(kFixtures / "teacher_resize.safetensors");
  Radio radio = load_radio(kRadioWeights, radio_options("radio-tiny"));
  // A 24 x 24 policy image, a 16 x 16 teacher (2 x 2 patches).
  auto down = make_teacher(tiny_teacher(16), 24);
  EXPECT_EQ(down->resolution(), 16);
  EXPECT_EQ(down->tokens(24), 4);
  const auto z = down->encode(ref.at("in.down"));
  EXPECT_EQ(z.sizes(), torch::IntArrayRef({2, 4, 32}));
  const auto expected = radio->encode(ref.at("down.aa"));
  EXPECT_LE(max_rel(z, expected), 1e-5);
  // Not the aliased resize: the two references give features this far apart.
  const auto plain = radio->encode(ref.at("down.plain"));
  EXPECT_GT(max_rel(plain, expected), 1e-3);
  EXPECT_GT(max_rel(z, plain), 1e-3);
  // Upscaling (12 -> 16) is plain bilinear.
  EXPECT_LE(max_rel(down->encode(ref.at("in.up")), radio->encode(ref.at("up"))), 1e-5);
}

TEST(TeacherSeam, ResolutionDefaultsToThePolicySizeRoundedDownToThePatch) {
  auto teacher = make_teacher(tiny_teacher(), 70);
  EXPECT_EQ(teacher->resolution(), 64);
  EXPECT_EQ(teacher->tokens(70), 64);
  EXPECT_EQ(teacher->tokens(1), 64);  // every input is resized to the resolution first
  EXPECT_EQ(teacher->encode(torch::zeros({1, 3, 70, 70})).sizes(), torch::IntArrayRef({1, 64, 32}));
  EXPECT_NE(error_of([&] { teacher->tokens(0); }).find("image size must be positive, got 0"), std::string::npos);
}

TEST(TeacherSeam, RandomTeachersAreSeededAndLeaveTheGlobalStreamAlone) {
  TeacherOptions options;
  options.name = "radio-tiny";
  options.init_seed = 3;
  torch::manual_seed(5);
  const auto before = torch::rand({4});
  torch::manual_seed(5);
  auto a = make_teacher(options, 32);
  EXPECT_TRUE(torch::equal(torch::rand({4}), before));
  auto b = make_teacher(options, 32);
  options.init_seed = 4;
  auto c = make_teacher(options, 32);
  const auto x = torch::rand({1, 3, 32, 32}) * 2 - 1;
  const auto za = a->encode(x);
  EXPECT_TRUE(torch::equal(za, b->encode(x)));
  EXPECT_FALSE(torch::equal(za, c->encode(x)));
}

TEST(TeacherSeam, Bfloat16TeacherReturnsFloat32) {
  auto options = tiny_teacher();
  options.dtype = "bfloat16";
  auto bf16 = make_teacher(options, 32);
  auto f32 = make_teacher(tiny_teacher(), 32);
  const auto x = torch::rand({1, 3, 32, 32}) * 2 - 1;
  const auto z = bf16->encode(x);
  EXPECT_EQ(z.scalar_type(), torch::kFloat);
  EXPECT_LE(max_rel(z, f32->encode(x)), 0.1);  // bf16 has 8 bits of mantissa
}

TEST(TeacherSeam, ErrorsNameTheSettingOrTensor) {
  const auto expect = [](const std::function<void()>& fn, const std::string& text) {
    const auto msg = error_of(fn);
    EXPECT_NE(msg.find(text), std::string::npos) << msg;
    EXPECT_EQ(msg.find('\n'), std::string::npos) << msg;
  };
  auto options = tiny_teacher();
  options.name = "radio-h";
  expect([&] { make_teacher(options, 64); }, "known: radio-l, radio-tiny");
  expect([&] { make_teacher(tiny_teacher(20), 64); },
         "teacher.image_size 20 must be a positive multiple of radio-tiny's patch size 8");
  expect([&] { make_teacher(tiny_teacher(-8), 64); }, "teacher.image_size -8 must be a positive multiple");
  expect([&] { make_teacher(tiny_teacher(), 4); }, "the policy's image size is 4");
  options = tiny_teacher();
  options.dtype = "float16";
  expect([&] { make_teacher(options, 64); }, "teacher.dtype 'float16' is not supported");
  options = tiny_teacher();
  options.weights = kFixtures / "absent.safetensors";
  expect([&] { make_teacher(options, 64); }, "absent.safetensors");

  auto teacher = make_teacher(tiny_teacher(), 64);
  expect(
      [&] {
        teacher->encode(torch::zeros({3, 64, 64}));
      },
      "radio-tiny: teacher images must be float [B, 3, S, S] in [-1, 1], got Float [3, 64, 64]");
  expect([&] { teacher->encode(torch::zeros({1, 3, 64, 48})); }, "got Float [1, 3, 64, 48]");
  expect([&] { teacher->encode(torch::zeros({1, 3, 64, 64}, torch::kByte)); }, "got Byte [1, 3, 64, 64]");
  expect([&] { teacher->encode(torch::Tensor()); }, "got undefined");
}

}  // namespace
}  // namespace fibertune
