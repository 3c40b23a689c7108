// pi0.5 behaviour on the tiny twin: the hook's invariances, masking, the loss definition,
// deterministic sampling, freezing, mixed precision and input errors.
#include <gtest/gtest.h>

#include "core/error.h"
#include "pi05_support.h"
#include "support/test_support.h"

namespace fibertune {
namespace {

using testing::error_of;
using testing::pi05_reference;
using testing::relative_error;

struct Fixture {
  Pi05 model = testing::reference_pi05();
  Pi05Observation obs = pi05_reference().observation();
  torch::Tensor actions = pi05_reference()["in.actions"];
  int64_t action_dim = pi05_reference()["in.action_dim"].item<int64_t>();
  FlowSample sample{pi05_reference()["in.noise"], pi05_reference()["in.time"]};
};

TEST(Pi05, HookedTokensDoNotDependOnTimeOrNoise) {
  Fixture f;
  const FiberTuneHook hook{true, 2, 0};
  const auto a = f.model->forward_train(f.obs, f.actions, f.action_dim, hook, f.sample);
  const FlowSample other{torch::randn_like(f.sample.noise), torch::tensor({0.95F, 0.01F})};
  const auto b = f.model->forward_train(f.obs, f.actions, f.action_dim, hook, other);
  EXPECT_TRUE(torch::allclose(a.hooked, b.hooked, 0, 1e-6));
  EXPECT_GT((a.v_t - b.v_t).abs().max().item<double>(), 1e-3);  // the expert does see them
  // Layer 0 is the projector output of that camera.
  Pi05Trace trace;
  const auto c = f.model->forward_train(f.obs, f.actions, f.action_dim, {true, 0, 1}, f.sample, &trace);
  EXPECT_TRUE(torch::equal(c.hooked, trace.at("prefix_embeds").narrow(1, 16, 16)));
}

TEST(Pi05, MaskedCameraAndPadTokensDoNotReachTheActions) {
  Fixture f;
  const FiberTuneHook off{false};
  const auto base = f.model->forward_train(f.obs, f.actions, f.action_dim, off, f.sample);
  auto obs = f.obs;
  obs.images = obs.images.clone();
  obs.images[1][1].uniform_(-1, 1);  // sample 1's camera 1 is masked
  obs.tokens = obs.tokens.clone();
  obs.tokens[1].narrow(0, 13, 11).fill_(5);  // its pad tokens
  const auto changed = f.model->forward_train(obs, f.actions, f.action_dim, off, f.sample);
  EXPECT_LT((changed.v_t - base.v_t).abs().max().item<double>(), 1e-6);
  EXPECT_FALSE(base.hooked.defined());
  // A visible camera does reach them.
  obs.images[0][1].uniform_(-1, 1);
  const auto seen = f.model->forward_train(obs, f.actions, f.action_dim, off, f.sample);
  EXPECT_GT((seen.v_t[0] - base.v_t[0]).abs().max().item<double>(), 1e-4);
}

TEST(Pi05, LossIsMseOverTheRealActionDims) {
  Fixture f;
  const auto out = f.model->forward_train(f.obs, f.actions, f.action_dim, {false}, f.sample);
  const auto target = f.sample.noise - f.actions;
  const auto expected = (out.v_t - target).pow(2).narrow(2, 0, f.action_dim).mean();
  EXPECT_NEAR(out.task_loss.item<double>(), expected.item<double>(), 1e-6);
  const auto all = f.model->forward_train(f.obs, f.actions, 0, {false}, f.sample);
  EXPECT_NEAR(all.task_loss.item<double>(), (all.v_t - target).pow(2).mean().item<double>(), 1e-6);
}

TEST(Pi05, LastPrefixLayerGetsNoGradientFromTheLoss) {
  Fixture f;
  const auto out = f.model->forward_train(f.obs, f.actions, f.action_dim, {false}, f.sample);
  out.task_loss.backward();
  auto& last = f.model->language_model().layer(f.model->config.language.depth - 1);
  EXPECT_FALSE(last.self_attn->q_proj->weight.grad().defined());
  EXPECT_FALSE(last.mlp->down_proj->weight.grad().defined());
  EXPECT_TRUE(last.self_attn->k_proj->weight.grad().defined());
  EXPECT_GT(last.self_attn->v_proj->weight.grad().abs().max().item<double>(), 0.0);
}

TEST(Pi05, FreshExpertGatesAreClosed) {
  // Zero-initialised adaRMS denses give gate 0: only the denses, the heads and the time MLP's
  // output get gradient at first; the gated branches get exactly zero.
  torch::manual_seed(0);
  Pi05 model(pi05_config("pi05-tiny"));
  Fixture f;
  const auto out = model->forward_train(f.obs, f.actions, f.action_dim, {false}, f.sample);
  out.task_loss.backward();
  EXPECT_GT(model->expert().layer(0).input_layernorm->dense->weight.grad().abs().max().item<double>(), 0.0);
  EXPECT_GT(model->expert().norm->dense->weight.grad().abs().max().item<double>(), 0.0);
  EXPECT_GT(model->action_in_proj->weight.grad().abs().max().item<double>(), 0.0);
  EXPECT_EQ(model->expert().layer(0).self_attn->q_proj->weight.grad().abs().max().item<double>(), 0.0);
  EXPECT_EQ(model->expert().layer(2).mlp->down_proj->weight.grad().abs().max().item<double>(), 0.0);
}

TEST(Pi05, SamplingIsDeterministicForASeed) {
  Fixture f;
  auto g1 = make_generator(7), g2 = make_generator(7), g3 = make_generator(8);
  const auto a = f.model->sample_actions(f.obs, g1);
  const auto b = f.model->sample_actions(f.obs, g2);
  const auto c = f.model->sample_actions(f.obs, g3);
  EXPECT_EQ(a.sizes(), torch::IntArrayRef({2, 50, 32}));
  EXPECT_TRUE(torch::equal(a, b));
  EXPECT_FALSE(torch::allclose(a, c));
  EXPECT_FALSE(a.requires_grad());
}

TEST(Pi05, FlowTimeFollowsBetaOnePointFiveOne) {
  auto g = make_generator(3);
  const auto s = draw_flow_sample(20000, 1, 1, g);
  EXPECT_GE(s.time.min().item<double>(), 0.001);
  EXPECT_LE(s.time.max().item<double>(), 1.0);
  // Beta(1.5, 1): mean 0.6, P(X <= 0.5) = 0.5^1.5.
  const auto x = (s.time - 0.001) / 0.999;
  EXPECT_NEAR(x.mean().item<double>(), 0.6, 0.01);
  EXPECT_NEAR((x <= 0.5).to(torch::kFloat).mean().item<double>(), std::pow(0.5, 1.5), 0.01);
  EXPECT_NEAR(s.noise.std().item<double>(), 1.0, 0.03);
  auto g2 = make_generator(3);
  EXPECT_TRUE(torch::equal(draw_flow_sample(20000, 1, 1, g2).time, s.time));
}

TEST(Pi05, FreezeOptions) {
  Fixture f;
  f.model->set_frozen(/*freeze_vision_encoder=*/true, /*train_expert_only=*/false);
  for (const auto& p : f.model->named_parameters()) {
    const bool vision = p.key().find("vision_tower") != std::string::npos;
    EXPECT_EQ(p.value().requires_grad(), !vision) << p.key();
  }
  f.model->set_frozen(false, true);
  for (const auto& p : f.model->named_parameters()) {
    const bool vlm = p.key().starts_with("paligemma_with_expert.paligemma.");
    EXPECT_EQ(p.value().requires_grad(), !vlm) << p.key();
  }
  const auto out = f.model->forward_train(f.obs, f.actions, f.action_dim, {true, 2, 0}, f.sample);
  out.task_loss.backward({}, /*retain_graph=*/true);
  EXPECT_TRUE(f.model->expert().layer(0).self_attn->q_proj->weight.grad().defined());
  EXPECT_TRUE(f.model->action_in_proj->weight.grad().defined());
  EXPECT_FALSE(f.model->language_model().layer(0).self_attn->k_proj->weight.grad().defined());
  // The prefix attends to the action keys only through exactly-zero weights (the finite mask),
  // so the hooked tokens carry no gradient into the expert.
  const auto g = torch::autograd::grad({out.hooked.sum()}, {f.model->expert().layer(0).self_attn->v_proj->weight}, {},
                                       /*retain_graph=*/false, /*create_graph=*/false, /*allow_unused=*/true)[0];
  EXPECT_TRUE(!g.defined() || g.abs().max().item<double>() == 0.0);
}

TEST(Pi05, BFloat16KeepsLeRobotsFloat32Modules) {
  Fixture f;
  const auto ref = f.model->forward_train(f.obs, f.actions, f.action_dim, {true, 2, 0}, f.sample);
  f.model->set_precision(torch::kBFloat16);
  for (const auto& p : f.model->named_parameters()) {
    const auto& n = p.key();
    const bool keep = n.find("vision_tower") != std::string::npos ||
                      n.find("multi_modal_projector") != std::string::npos ||
                      n.find("layernorm") != std::string::npos || n.find(".norm.") != std::string::npos ||
                      n.starts_with("action_out_proj");
    EXPECT_EQ(p.value().scalar_type(), keep ? torch::kFloat : torch::kBFloat16) << n;
  }
  const auto out = f.model->forward_train(f.obs, f.actions, f.action_dim, {true, 2, 0}, f.sample);
  EXPECT_EQ(out.task_loss.scalar_type(), torch::kFloat);
  EXPECT_EQ(out.hooked.scalar_type(), torch::kFloat);
  EXPECT_LE(relative_error(out.v_t, ref.v_t), 0.05);
  EXPECT_LE(relative_error(out.hooked, ref.hooked), 0.05);
  out.task_loss.backward();
  EXPECT_EQ(f.model->expert().layer(0).mlp->up_proj->weight.grad().scalar_type(), torch::kBFloat16);
  const auto actions = f.model->sample_actions(f.obs, f.sample.noise);
  EXPECT_TRUE(torch::isfinite(actions).all().item<bool>());
  EXPECT_NE(error_of([&] { f.model->set_precision(torch::kHalf); }).find("float32 or bfloat16"), std::string::npos);
}

TEST(Pi05, BadInputsAreOneLineErrors) {
  Fixture f;
  auto obs = f.obs;
  obs.images = torch::zeros({2, 2, 3, 32, 32});
  EXPECT_NE(error_of([&] {
              f.model->forward_train(obs, f.actions, 7, {}, f.sample);
            }).find("images must be [B, C, 3, 64, 64], got [2, 2, 3, 32, 32]"),
            std::string::npos);
  EXPECT_NE(error_of([&] {
              f.model->forward_train(f.obs, f.actions.narrow(2, 0, 7), 7, {}, f.sample);
            }).find("actions must be [2, 50, 32]"),
            std::string::npos);
  obs = f.obs;
  obs.tokens = obs.tokens.clone();
  obs.tokens[0][0] = 768;
  EXPECT_NE(
      error_of([&] { f.model->forward_train(obs, f.actions, 7, {}, f.sample); }).find("token ids must lie in [0, 768)"),
      std::string::npos);
  obs = f.obs;
  obs.image_masks = obs.image_masks.to(torch::kLong);
  EXPECT_NE(error_of([&] { f.model->sample_actions(obs, f.sample.noise); }).find("image_masks must be bool"),
            std::string::npos);
  EXPECT_NE(error_of([&] {
              f.model->forward_train(f.obs, f.actions, 7, {true, 3, 0}, f.sample);
            }).find("hook layer 3"),
            std::string::npos);
  EXPECT_NE(error_of([&] { pi05_config("pi06"); }).find("known: pi05, pi05-tiny"), std::string::npos);
}

}  // namespace
}  // namespace fibertune
