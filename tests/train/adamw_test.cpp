// AdamW against LibTorch's own torch::optim::AdamW (+ torch::nn::utils::clip_grad_norm_),
// configured identically, in float64 for both implementations (the fused CPU pass and the
// batched foreach ops that CUDA uses); skipped gradients, exact resume, state errors and
// bfloat16 parameters with float32 moments.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <string>
#include <utility>
#include <vector>

#include "support/test_support.h"
#include "train/adamw.h"

namespace fibertune {
namespace {

using testing::expect_error;
using Named = std::vector<std::pair<std::string, torch::Tensor>>;

const std::vector<std::vector<int64_t>> kShapes = {{3, 4}, {5}, {2, 3, 2}, {1}};

// Leaf parameters of kShapes with seeded values; `transposed` makes the first one a
// non-contiguous leaf (a transposed storage), which takes the foreach path.
Named make_params(torch::ScalarType dtype, bool transposed = false) {
  torch::manual_seed(7);
  Named out;
  for (size_t i = 0; i < kShapes.size(); ++i) {
    auto t = torch::randn(kShapes[i], torch::kFloat64);
    if (i == 0 && transposed) t = torch::randn({kShapes[i][1], kShapes[i][0]}, torch::kFloat64).t();
    std::string name = "p";  // (not "p" + to_string: GCC 12 warns falsely on that)
    name += std::to_string(i);
    out.emplace_back(name, t.to(dtype).detach().requires_grad_(true));
  }
  return out;
}

// A copy of `params` (same names, values and strides, new storage).
Named clone_params(const Named& params) {
  Named out;
  for (const auto& [name, p] : params) {
    auto c = torch::empty_strided(p.sizes(), p.strides(), p.options());
    c.copy_(p.detach());
    out.emplace_back(name, c.requires_grad_(true));
  }
  return out;
}

std::vector<torch::Tensor> tensors(const Named& params) {
  std::vector<torch::Tensor> out;
  for (const auto& [name, p] : params) out.push_back(p);
  return out;
}

// The gradient of parameter i at step s: seeded, scaled by `scale`.
torch::Tensor grad_for(size_t i, int64_t s, double scale, torch::ScalarType dtype) {
  torch::manual_seed(1000 + 31 * s + static_cast<int64_t>(i));
  return (torch::randn(kShapes[i], torch::kFloat64) * scale).to(dtype);
}

void set_grads(const Named& params, int64_t s, double scale) {
  for (size_t i = 0; i < params.size(); ++i)
    params[i].second.mutable_grad() = grad_for(i, s, scale, params[i].second.scalar_type());
}

double max_rel(const torch::Tensor& a, const torch::Tensor& b) {
  const double denom = std::max(b.abs().max().item<double>(), 1e-300);
  return (a - b).abs().max().item<double>() / denom;
}

// The options both optimisers share: LeRobot's betas, a non-trivial decay.
AdamWOptions test_options(double clip) {
  AdamWOptions o;
  o.lr = 1e-2;
  o.beta1 = 0.9;
  o.beta2 = 0.95;
  o.eps = 1e-8;
  o.weight_decay = 0.1;
  o.grad_clip_norm = clip;
  return o;
}

torch::optim::AdamW torch_adamw(const Named& params, const AdamWOptions& o) {
  return torch::optim::AdamW(
      tensors(params),
      torch::optim::AdamWOptions(o.lr).betas({o.beta1, o.beta2}).eps(o.eps).weight_decay(o.weight_decay));
}

void set_torch_lr(torch::optim::AdamW& opt, double lr) {
  static_cast<torch::optim::AdamWOptions&>(opt.param_groups()[0].options()).lr(lr);
}

const torch::optim::AdamWParamState& torch_state(torch::optim::AdamW& opt, const torch::Tensor& p) {
  return static_cast<const torch::optim::AdamWParamState&>(
      *opt.state().at(c10::guts::to_string(p.unsafeGetTensorImpl())));
}

double lr_at(int64_t s) { return 1e-2 * (1.0 + 0.05 * static_cast<double>(s)); }  // a varying schedule

class AdamWParity : public ::testing::TestWithParam<std::tuple<AdamWKernel, bool>> {};

// 20 steps with a varying rate; gradients large enough (scale 3) that clipping acts on every
// step, or unclipped. Parameters, moments, step counts and returned norms must agree.
TEST_P(AdamWParity, MatchesTorchAdamWInFloat64) {
  const auto [kernel, clip] = GetParam();
  const auto o = test_options(clip ? 1.0 : 0.0);
  const auto ours_p = make_params(torch::kFloat64, /*transposed=*/kernel == AdamWKernel::kAuto);
  const auto ref_p = clone_params(ours_p);
  AdamW ours(ours_p, o, kernel);
  auto ref = torch_adamw(ref_p, o);
  for (int64_t s = 0; s < 20; ++s) {
    set_grads(ours_p, s, 3.0);
    set_grads(ref_p, s, 3.0);
    if (clip) {
      const double norm = ours.clip_gradients().item<double>();
      const double ref_norm = torch::nn::utils::clip_grad_norm_(tensors(ref_p), 1.0);
      EXPECT_NEAR(norm, ref_norm, 1e-12 * ref_norm) << "step " << s;
      EXPECT_GT(norm, 1.0);  // clipping is active
    }
    ours.step(lr_at(s));
    set_torch_lr(ref, lr_at(s));
    ref.step();
    for (size_t i = 0; i < ours_p.size(); ++i)
      ASSERT_LE(max_rel(ours_p[i].second, ref_p[i].second), 1e-12) << "step " << s << " param " << i;
  }
  const auto state = ours.state();
  EXPECT_EQ(state.at("step").item<int64_t>(), 20);
  for (size_t i = 0; i < ours_p.size(); ++i) {
    const auto& name = ours_p[i].first;
    const auto& ts = torch_state(ref, ref_p[i].second);
    EXPECT_EQ(state.at("exp_avg." + name).scalar_type(), torch::kFloat64);  // float64 parameter
    EXPECT_LE(max_rel(state.at("exp_avg." + name), ts.exp_avg()), 1e-12) << name;
    EXPECT_LE(max_rel(state.at("exp_avg_sq." + name), ts.exp_avg_sq()), 1e-12) << name;
    EXPECT_EQ(state.at("param_step." + name).item<int64_t>(), ts.step());
  }
}

INSTANTIATE_TEST_SUITE_P(Kernels, AdamWParity,
                         ::testing::Combine(::testing::Values(AdamWKernel::kAuto, AdamWKernel::kFused,
                                                              AdamWKernel::kForeach),
                                            ::testing::Bool()));

TEST(AdamW, ClippingBelowTheLimitLeavesGradientsAlone) {
  const auto params = make_params(torch::kFloat64);
  AdamW opt(params, test_options(1e6));
  set_grads(params, 0, 1.0);
  std::vector<torch::Tensor> before;
  double expected = 0;
  for (const auto& [name, p] : params) {
    before.push_back(p.grad().clone());
    expected += p.grad().pow(2).sum().item<double>();
  }
  EXPECT_NEAR(opt.clip_gradients().item<double>(), std::sqrt(expected), 1e-12 * std::sqrt(expected));
  for (size_t i = 0; i < params.size(); ++i) EXPECT_TRUE(torch::equal(params[i].second.grad(), before[i]));
  // grad_clip_norm 0 measures without scaling; no gradients at all measure 0.
  AdamW measure(params, test_options(0.0));
  set_grads(params, 0, 100.0);
  EXPECT_GT(measure.clip_gradients().item<double>(), 100.0);
  EXPECT_TRUE(torch::equal(params[0].second.grad(), grad_for(0, 0, 100.0, torch::kFloat64)));
  measure.zero_grad();
  EXPECT_FALSE(params[0].second.grad().defined());
  EXPECT_EQ(measure.clip_gradients().item<double>(), 0.0);
}

// The coefficient is applied by the next step() as it reads the gradients (they are not
// rewritten); zero_grad() drops it, a failed step() keeps everything as it was.
TEST(AdamW, ClippingCoefficientIsAppliedByTheNextStep) {
  const auto params = make_params(torch::kFloat64);
  AdamW opt(params, test_options(1.0));
  set_grads(params, 0, 3.0);
  const auto g0 = params[0].second.grad().clone();
  const double norm = opt.clip_gradients().item<double>();
  ASSERT_GT(norm, 1.0);
  EXPECT_DOUBLE_EQ(opt.pending_grad_scale(), 1.0 / (norm + 1e-6));
  EXPECT_TRUE(torch::equal(params[0].second.grad(), g0));
  opt.zero_grad();
  EXPECT_EQ(opt.pending_grad_scale(), 1.0);
  set_grads(params, 0, 3.0);
  opt.clip_gradients();
  params[2].second.mutable_grad() = torch::zeros({7}, torch::kFloat64);
  const auto p0 = params[0].second.detach().clone();
  expect_error([&] { opt.step(1e-3); }, {"gradient of 'p2'"});
  EXPECT_TRUE(torch::equal(params[0].second, p0));  // checked before anything changed
  EXPECT_EQ(opt.steps(), 0);
  set_grads(params, 0, 3.0);
  opt.step(1e-3);
  EXPECT_EQ(opt.pending_grad_scale(), 1.0);
}

// Parameter p1 has a gradient only on even steps: on the others it, its moments and its step
// count stay as they were, and its bias corrections use its own count, as in torch.
TEST(AdamW, ParameterWithoutGradientIsUntouchedAndItsCountLags) {
  for (auto kernel : {AdamWKernel::kFused, AdamWKernel::kForeach}) {
    const auto o = test_options(0.0);
    const auto ours_p = make_params(torch::kFloat64);
    const auto ref_p = clone_params(ours_p);
    AdamW ours(ours_p, o, kernel);
    auto ref = torch_adamw(ref_p, o);
    for (int64_t s = 0; s < 9; ++s) {
      set_grads(ours_p, s, 1.0);
      set_grads(ref_p, s, 1.0);
      if (s % 2 == 1) {
        ours_p[1].second.mutable_grad().reset();
        ref_p[1].second.mutable_grad().reset();
      }
      const auto p1 = ours_p[1].second.detach().clone();
      const auto m1 = s > 0 ? ours.state().at("exp_avg.p1") : torch::Tensor();
      ours.step(o.lr);
      ref.step();
      if (s % 2 == 1) {
        EXPECT_TRUE(torch::equal(ours_p[1].second, p1)) << "step " << s;
        EXPECT_TRUE(torch::equal(ours.state().at("exp_avg.p1"), m1)) << "step " << s;
      }
      for (size_t i = 0; i < ours_p.size(); ++i)
        ASSERT_LE(max_rel(ours_p[i].second, ref_p[i].second), 1e-12) << "step " << s << " param " << i;
    }
    const auto state = ours.state();
    EXPECT_EQ(state.at("step").item<int64_t>(), 9);
    EXPECT_EQ(state.at("param_step.p0").item<int64_t>(), 9);
    EXPECT_EQ(state.at("param_step.p1").item<int64_t>(), 5);  // steps 0, 2, 4, 6, 8
    EXPECT_EQ(torch_state(ref, ref_p[1].second).step(), 5);
  }
}

// Resuming after k steps from state() into a fresh optimiser over the saved parameter values
// reproduces the uninterrupted run bit for bit.
TEST(AdamW, ResumeFromStateIsBitExact) {
  for (auto dtype : {torch::kFloat32, torch::kBFloat16}) {
    for (auto kernel : {AdamWKernel::kFused, AdamWKernel::kForeach}) {
      const auto o = test_options(1.0);
      const auto full_p = make_params(dtype);
      const auto part_p = clone_params(full_p);
      AdamW full(full_p, o, kernel);
      const auto run = [&](AdamW& opt, const Named& params, int64_t s) {
        set_grads(params, s, 3.0);
        if (s == 2) params[3].second.mutable_grad().reset();  // a lagging count survives the resume
        opt.clip_gradients();
        opt.step(lr_at(s));
      };
      for (int64_t s = 0; s < 12; ++s) run(full, full_p, s);

      std::map<std::string, torch::Tensor> saved;
      Named restart_p;  // the parameters as they were when the state was saved
      {
        AdamW first(part_p, o, kernel);
        for (int64_t s = 0; s < 5; ++s) run(first, part_p, s);
        saved = first.state();
        restart_p = clone_params(part_p);
        const auto snapshot = saved.at("exp_avg.p0").clone();
        run(first, part_p, 5);  // the saved state is a copy: later steps leave it alone
        EXPECT_TRUE(torch::equal(saved.at("exp_avg.p0"), snapshot));
      }
      AdamW resumed(restart_p, o, kernel);
      resumed.load_state(saved);
      EXPECT_EQ(resumed.steps(), 5);
      for (int64_t s = 5; s < 12; ++s) run(resumed, restart_p, s);
      for (size_t i = 0; i < full_p.size(); ++i)
        EXPECT_TRUE(torch::equal(full_p[i].second, restart_p[i].second)) << "param " << i;
      const auto a = full.state(), b = resumed.state();
      ASSERT_EQ(a.size(), b.size());
      for (const auto& [key, t] : a) EXPECT_TRUE(torch::equal(t, b.at(key))) << key;
      EXPECT_EQ(a.at("param_step.p3").item<int64_t>(), 11);
    }
  }
}

TEST(AdamW, LoadStateListsEveryProblemAndChangesNothing) {
  const auto params = make_params(torch::kFloat32);
  AdamW opt(params, test_options(1.0));
  set_grads(params, 0, 1.0);
  opt.step(1e-3);
  const auto good = opt.state();
  auto bad = good;
  bad.erase("exp_avg.p0");
  bad.erase("param_step.p2");
  bad["bogus"] = torch::zeros({1});
  bad["exp_avg_sq.p1"] = torch::zeros({4});
  bad["param_step.p3"] = torch::zeros({}, torch::kFloat32);
  bad["exp_avg.p2"] = torch::zeros({2, 3, 2}, torch::kLong);
  expect_error([&] { opt.load_state(bad); },
               {"missing exp_avg.p0, param_step.p2", "unexpected bogus",
                "exp_avg_sq.p1 is float32 [4], expected a floating-point tensor of shape [5]",
                "param_step.p3 is float32 [], expected an int64 scalar", "exp_avg.p2 is int64 [2, 3, 2]"});
  auto ahead = good;
  ahead["param_step.p0"] = torch::tensor(int64_t{7});
  expect_error([&] { opt.load_state(ahead); }, {"param_step.p0 is 7, expected in [0, step = 1]"});
  const auto after = opt.state();
  for (const auto& [key, t] : good) EXPECT_TRUE(torch::equal(t, after.at(key))) << key;
  // The good state loads (moments converted and placed; counts restored).
  AdamW fresh(clone_params(params), test_options(1.0));
  fresh.load_state(good);
  EXPECT_EQ(fresh.steps(), 1);
  for (const auto& [key, t] : fresh.state()) EXPECT_TRUE(torch::equal(t, good.at(key))) << key;
}

TEST(AdamW, BFloat16ParametersKeepFloat32Moments) {
  // Gradients that bfloat16 represents exactly, whose running averages it does not: float32
  // moments hold them, so the bfloat16 run's moments equal a float32 run's bit for bit, while
  // torch's AdamW on bfloat16 tensors (bfloat16 moments) drifts. The parameter itself is
  // rounded once per step, so it stays within half an ulp per step of the float32 master run
  // (a bfloat16 parameter cannot hold a change below half an ulp: that would need a float32
  // master copy).
  const int64_t steps = 40;
  auto o = test_options(0.0);
  o.lr = 1e-3;
  for (auto kernel : {AdamWKernel::kFused, AdamWKernel::kForeach}) {
    torch::manual_seed(3);
    const auto init = (torch::rand({64}) * 0.01 + 0.05).to(torch::kBFloat16);
    const auto bf = init.clone().requires_grad_(true);
    const auto master = init.to(torch::kFloat32).requires_grad_(true);
    const auto tb = init.clone().requires_grad_(true);
    AdamW ours({{"w", bf}}, o, kernel);
    AdamW ref({{"w", master}}, o, kernel);
    torch::optim::AdamW torch_bf(
        {tb}, torch::optim::AdamWOptions(o.lr).betas({o.beta1, o.beta2}).weight_decay(o.weight_decay));
    for (int64_t s = 0; s < steps; ++s) {
      torch::manual_seed(100 + s);
      const auto g = (torch::rand({64}) + 0.5).to(torch::kBFloat16);  // positive: every step moves
      bf.mutable_grad() = g.clone();
      master.mutable_grad() = g.to(torch::kFloat32);
      tb.mutable_grad() = g.clone();
      ours.step(o.lr);
      ref.step(o.lr);
      torch_bf.step();
    }
    const auto a = ours.state(), b = ref.state();
    EXPECT_EQ(a.at("exp_avg.w").scalar_type(), torch::kFloat32);
    EXPECT_TRUE(torch::equal(a.at("exp_avg.w"), b.at("exp_avg.w")));
    EXPECT_TRUE(torch::equal(a.at("exp_avg_sq.w"), b.at("exp_avg_sq.w")));
    const auto& tbs = torch_state(torch_bf, tb);
    EXPECT_EQ(tbs.exp_avg_sq().scalar_type(), torch::kBFloat16);
    EXPECT_GT(max_rel(tbs.exp_avg().to(torch::kFloat32), b.at("exp_avg.w")), 1e-3);
    EXPECT_GT(max_rel(tbs.exp_avg_sq().to(torch::kFloat32), b.at("exp_avg_sq.w")), 1e-3);
    // The values stay below 2^-4 (ulp 2^-12): each step's rounding adds at most half of it.
    const double bound = static_cast<double>(steps) * 0.5 * std::ldexp(1.0, -12);
    EXPECT_LE((bf.to(torch::kFloat32) - master).abs().max().item<double>(), bound);
    EXPECT_GT((init.to(torch::kFloat32) - master).abs().min().item<double>(), 0.01);  // they moved
  }
}

TEST(AdamW, BFloat16UpdateIsRoundedOnce) {
  // p = 1.5 (ulp 2^-7). Decay and the first Adam step (about lr for any gradient) each move it
  // by 0.3 ulp: rounded separately both are lost, rounded once they move it down one ulp.
  AdamWOptions o = test_options(0.0);
  o.lr = 0.3 * std::ldexp(1.0, -7);
  o.weight_decay = 0.3 * std::ldexp(1.0, -7) / (o.lr * 1.5);
  for (auto kernel : {AdamWKernel::kFused, AdamWKernel::kForeach}) {
    const auto p = torch::full({4}, 1.5, torch::kBFloat16).requires_grad_(true);
    AdamW opt({{"p", p}}, o, kernel);
    p.mutable_grad() = torch::ones({4}, torch::kBFloat16);
    opt.step(o.lr);
    EXPECT_TRUE(torch::equal(p, torch::full({4}, 1.5 - std::ldexp(1.0, -7), torch::kBFloat16)));
  }
}

TEST(AdamW, FusedAndForeachAgreeInFloat32) {
  const auto a_p = make_params(torch::kFloat32), b_p = clone_params(a_p);
  AdamW a(a_p, test_options(1.0), AdamWKernel::kFused), b(b_p, test_options(1.0), AdamWKernel::kForeach);
  for (int64_t s = 0; s < 20; ++s) {
    set_grads(a_p, s, 3.0);
    set_grads(b_p, s, 3.0);
    EXPECT_EQ(a.clip_gradients().item<double>(), b.clip_gradients().item<double>());
    a.step(lr_at(s));
    b.step(lr_at(s));
  }
  for (size_t i = 0; i < a_p.size(); ++i) EXPECT_LE(max_rel(a_p[i].second, b_p[i].second), 1e-5) << i;
}

TEST(AdamW, InvalidParametersAndOptionsAreNamed) {
  const auto leaf = torch::zeros({2}).requires_grad_(true);
  expect_error([&] { AdamW({{"a", leaf * 2}}, {}); }, {"'a'", "not a leaf"});
  expect_error([&] { AdamW({{"a", torch::zeros({2})}}, {}); }, {"'a'", "does not require grad"});
  expect_error(
      [&] {
        AdamW({{"a", leaf}, {"a", torch::zeros({1}).requires_grad_(true)}}, {});
      },
      {"'a'", "listed twice"});
  expect_error([&] { AdamW({{"a", leaf}, {"b", leaf}}, {}); }, {"'b'", "same tensor"});
  expect_error([&] { AdamW({{"i", torch::zeros({2}, torch::kLong)}}, {}); }, {"'i'", "int64"});
  expect_error([&] { AdamW({}, {}); }, {"no parameters"});
  AdamWOptions o;
  o.beta2 = 1.0;
  expect_error([&] { AdamW({{"a", leaf}}, o); }, {"optim.beta2", "[0, 1)"});
  o = {};
  o.grad_clip_norm = -1;
  expect_error([&] { AdamW({{"a", leaf}}, o); }, {"optim.grad_clip_norm"});
  AdamW opt({{"a", leaf}}, {});
  expect_error([&] { opt.step(-1.0); }, {"learning rate", "-1"});
  leaf.mutable_grad() = torch::zeros({3});
  expect_error([&] { opt.step(1e-3); }, {"gradient of 'a'", "[3]", "[2]"});
  expect_error([&] { opt.clip_gradients(); }, {"gradient of 'a'"});
}

}  // namespace
}  // namespace fibertune
