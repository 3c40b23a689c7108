// The Objective: variants as data, the probe-before-filter order, checkpoints.
#include <gtest/gtest.h>

#include "core/error.h"

#include "objective/objective.h"

namespace fibertune {
namespace {

ObjectiveOptions small_options(Variant variant) {
  ObjectiveOptions o;
  o.variant = variant;
  o.adapter_hidden = 16;
  o.schedule.warmup_steps = 10;
  return o;
}

struct Batch {
  torch::Tensor tokens, teacher, actions;
};

Batch make_batch(int64_t teacher_tokens = 16) {
  return {torch::randn({4, 16, 12}).requires_grad_(true), torch::randn({4, teacher_tokens, 6}), torch::randn({4, 3})};
}

TEST(Objective, BaselineAddsNothing) {
  Objective objective(small_options(Variant::kBaseline), 12, 6, 3);
  const auto b = make_batch();
  const auto terms = objective.compute(b.tokens, b.teacher, b.actions, 100);
  EXPECT_FALSE(terms.weighted.defined());
  EXPECT_FALSE(terms.losses.align.defined());
  EXPECT_EQ(objective.probe(), nullptr);
  EXPECT_EQ(Objective::pressure(terms, torch::tensor(1.0)).item<double>(), 0.0);
}

TEST(Objective, EachVariantComputesExactlyItsTerms) {
  for (Variant v : all_variants()) {
    torch::manual_seed(0);
    Objective objective(small_options(v), 12, 6, 3);
    const auto b = make_batch();
    const auto terms = objective.compute(b.tokens, b.teacher, b.actions, 100);
    const auto spec = variant_spec(v);
    EXPECT_EQ(terms.losses.align.defined(), spec.align) << variant_name(v);
    EXPECT_EQ(terms.losses.rank.defined(), spec.rank) << variant_name(v);
    EXPECT_EQ(objective.probe() != nullptr, spec.filter) << variant_name(v);
    EXPECT_EQ(parse_variant(variant_name(v)), v);
    if (!spec.any()) continue;
    EXPECT_DOUBLE_EQ(terms.lambda_align, spec.align ? 0.0125 : 0.0);
    EXPECT_DOUBLE_EQ(terms.lambda_rank, spec.rank ? 0.00625 : 0.0);
    terms.weighted.backward();
    EXPECT_TRUE(b.tokens.grad().defined()) << variant_name(v);
    if (spec.filter) {
      EXPECT_EQ(objective.probe()->updates(), 1);
      EXPECT_GT(terms.removed_energy.item<double>(), 0.0);
    } else {
      EXPECT_TRUE(terms.losses.residual.is_same(b.tokens));
    }
    EXPECT_GT(Objective::pressure(terms, torch::tensor(2.0)).item<double>(), 0.0);
  }
  EXPECT_THROW(parse_variant("full"), Error);
}

TEST(Objective, NoGradientReachesProbeOrAdapter) {
  Objective objective(small_options(Variant::kFiberTune), 12, 6, 3);
  const auto b = make_batch();
  objective.compute(b.tokens, b.teacher, b.actions, 50).weighted.backward();
  for (const auto& p : objective.adapter()->parameters()) EXPECT_FALSE(p.grad().defined());
  EXPECT_FALSE(objective.probe()->weight().requires_grad());
}

TEST(Objective, FilterUsesTheProbeUpdatedOnThisBatch) {
  // After compute(), the residual must equal the filter built from the probe's current W.
  Objective objective(small_options(Variant::kResidualRank), 12, 6, 3);
  const auto b = make_batch();
  const auto terms = objective.compute(b.tokens, b.teacher, b.actions, 50);
  const RidgeFilter filter(objective.probe()->weight(), kDefaultRidgeEta);
  EXPECT_TRUE(torch::allclose(terms.losses.residual, filter.residual(b.tokens), 1e-5, 1e-6));
  EXPECT_GT(objective.probe()->weight().abs().max().item<double>(), 0.0);
}

TEST(Objective, WarmupScalesTheWeightedLoss) {
  Objective objective(small_options(Variant::kFullTokenAlign), 12, 6, 3);
  const auto b = make_batch();
  EXPECT_EQ(objective.compute(b.tokens, b.teacher, b.actions, 0).weighted.item<double>(), 0.0);
  const auto half = objective.compute(b.tokens, b.teacher, b.actions, 5);
  EXPECT_NEAR(half.weighted.item<double>(), 0.5 * 0.0125 * half.losses.align.item<double>(), 1e-9);
}

TEST(Objective, ResamplesTeacherGridAndPromotesHalfPrecision) {
  Objective objective(small_options(Variant::kFiberTune), 12, 6, 3);
  const auto b = make_batch(/*teacher_tokens=*/64);
  const auto bf16 = b.tokens.detach().to(torch::kBFloat16).requires_grad_(true);
  const auto terms = objective.compute(bf16, b.teacher, b.actions, 50);
  EXPECT_EQ(terms.weighted.scalar_type(), torch::kFloat);
  terms.weighted.backward();
  EXPECT_EQ(bf16.grad().scalar_type(), torch::kBFloat16);
  EXPECT_THROW(objective.compute(b.tokens, torch::randn({4, 15, 6}), b.actions, 50), Error);
  EXPECT_THROW(objective.compute(b.tokens, b.teacher, torch::randn({4, 2}), 50), Error);
}

TEST(Objective, StateRoundTripResumesIdentically) {
  torch::manual_seed(4);
  Objective a(small_options(Variant::kFiberTune), 12, 6, 3);
  std::vector<Batch> batches;
  for (int i = 0; i < 4; ++i) batches.push_back(make_batch());
  for (int i = 0; i < 2; ++i) a.compute(batches[i].tokens, batches[i].teacher, batches[i].actions, i);
  auto options = small_options(Variant::kFiberTune);
  options.adapter_seed = 99;  // a different init: the checkpoint must overwrite it
  Objective b(options, 12, 6, 3);
  b.load_state(a.state());
  for (int i = 2; i < 4; ++i) {
    const auto ta = a.compute(batches[i].tokens, batches[i].teacher, batches[i].actions, i);
    const auto tb = b.compute(batches[i].tokens, batches[i].teacher, batches[i].actions, i);
    EXPECT_TRUE(torch::equal(ta.weighted, tb.weighted));
  }
}

}  // namespace
}  // namespace fibertune
