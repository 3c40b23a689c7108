// The teacher's pretraining data (labelled renders) and its training, probing and saving, at
// the smallest sizes.
#include <gtest/gtest.h>

#include <vector>

#include "models/radio.h"
#include "pretrain/scene_set.h"
#include "pretrain/teacher_pretrain.h"
#include "sim/pickplace_env.h"
#include "support/test_support.h"

namespace fibertune::pretrain {
namespace {

using PretrainTest = fibertune::testing::TempDirTest;

SceneSetOptions small_set(int64_t scenes, uint64_t seed) {
  SceneSetOptions o;
  o.scenes = scenes;
  o.seed = seed;
  return o;
}

TEST(SceneSet, ShapesLabelsAndTheCycleOfColoursLayoutsAndDistractors) {
  const auto set = render_scene_set(small_set(48, 3));
  const int64_t colors = static_cast<int64_t>(sim::default_palette().size());
  ASSERT_EQ(set.size(), 48);
  EXPECT_EQ(set.num_classes, sim::kFirstColorClass + colors);
  EXPECT_EQ(set.images.sizes(), (std::vector<int64_t>{48, 3, 64, 64}));
  EXPECT_EQ(set.labels.sizes(), (std::vector<int64_t>{48, 64, set.num_classes}));
  EXPECT_GE(set.images.min().item<float>(), -1.0f);
  EXPECT_LE(set.images.max().item<float>(), 1.0f);
  // Every patch's fractions sum to one.
  EXPECT_LT((set.labels.sum(-1) - 1).abs().max().item<float>(), 1e-5f);
  for (int64_t i = 0; i < set.size(); ++i) {
    EXPECT_EQ(set.color[i].item<int64_t>(), i % colors);
    const int64_t distractors[] = {0, 1, 2};
    EXPECT_EQ(set.distractors[i].item<int64_t>(), distractors[(i / (3 * colors)) % 3]);
    // The task block is in view: its colour's class covers some pixels of the frame.
    EXPECT_GT(set.labels[i].select(1, sim::kFirstColorClass + i % colors).sum().item<float>(), 0.0f) << i;
  }
  // Scenes with distractors show a second colour.
  const auto colour_patches = (set.labels.slice(2, sim::kFirstColorClass) > 0).any(1).sum(1);  // [N]
  EXPECT_EQ(colour_patches[0].item<int64_t>(), 1);
  EXPECT_GE(colour_patches[3 * colors].item<int64_t>(), 2);
  // A pure function of the options (the frames of a shorter set go through a shorter video,
  // so only the labels are a prefix).
  const auto again = render_scene_set(small_set(4, 3));
  EXPECT_TRUE(torch::equal(again.labels, set.labels.slice(0, 0, 4)));
  EXPECT_TRUE(torch::equal(again.images, render_scene_set(small_set(4, 3)).images));
}

TEST(SceneSet, FramesGoThroughTheRecordersVideoCodec) {
  // The datasets hold AV1 video, so the teacher sees its renders as decoded frames: close to
  // the raw ones, not equal to them.
  auto raw_options = small_set(8, 5);
  raw_options.codec.reset();
  const auto raw = render_scene_set(raw_options), coded = render_scene_set(small_set(8, 5));
  EXPECT_TRUE(torch::equal(raw.labels, coded.labels));
  const double diff = (raw.images - coded.images).abs().mean().item<double>();
  EXPECT_GT(diff, 1e-3);
  EXPECT_LT(diff, 0.05);  // of a [-1, 1] range
}

TEST_F(PretrainTest, TrainingLowersTheLossAndTheSavedTeacherLoadsBack) {
  const auto train = render_scene_set(small_set(32, 4));
  const auto held_out = render_scene_set(small_set(16, 5));
  TeacherPretrainOptions o;
  o.steps = 30;
  o.batch_size = 16;
  o.warmup_steps = 5;
  o.log_every = 10;
  std::vector<double> losses;
  o.log = [&](int64_t, double loss) { losses.push_back(loss); };
  const auto result = pretrain_teacher(train, held_out, o);
  ASSERT_EQ(losses.size(), 3u);
  EXPECT_LT(losses.back(), losses.front());
  EXPECT_GT(result.patch_accuracy, 0.0);
  EXPECT_LE(result.patch_accuracy, 1.0);
  for (const auto& p : result.teacher->parameters()) EXPECT_FALSE(p.requires_grad());

  Radio teacher = result.teacher;
  const auto path = dir_ / "teacher.safetensors";
  save_teacher(teacher, path);
  Radio loaded = load_radio(path, radio_options("radio-tiny"));
  const auto images = (held_out.images.slice(0, 0, 4) + 1) / 2;
  EXPECT_TRUE(torch::equal(loaded->encode(images), teacher->encode(images)));
  // Training moved the weights away from the initialisation.
  Radio initial = initial_teacher("radio-tiny", o.init_seed);
  EXPECT_FALSE(torch::equal(initial->encode(images), teacher->encode(images)));
}

TEST(TeacherProbe, ReadsColourAndPositionFromTokensOfSingleBlockScenes) {
  const auto set = render_scene_set(small_set(64, 6));
  Radio teacher = initial_teacher("radio-tiny", 0);
  const auto probe = probe_teacher(teacher, set, 4);
  EXPECT_EQ(probe.scenes, (set.distractors == 0).sum().item<int64_t>());
  EXPECT_GE(probe.color_accuracy, 0.0);
  EXPECT_LE(probe.color_accuracy, 1.0);
  EXPECT_NEAR(probe.color_chance, 1.0 / 8, 0.1);
  EXPECT_GT(probe.position_spread_cm, 0.5);
  EXPECT_GT(probe.position_rmse_cm, 0.0);
  fibertune::testing::expect_error([&] { probe_teacher(teacher, set.slice(0, 4), 4); }, {"teacher probe", "folds"});
}

}  // namespace
}  // namespace fibertune::pretrain
