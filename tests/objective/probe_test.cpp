// The online action probe recovers a planted linear map (Appendix A.4) and its state
// round-trips exactly.
#include <gtest/gtest.h>

#include "core/error.h"

#include "objective/action_probe.h"

namespace fibertune {
namespace {

struct Planted {
  torch::Tensor j;  // [k, d] the map to recover
  torch::Tensor next_features(int64_t b) const { return torch::randn({b, j.size(1)}); }
};

double relative_distance(const torch::Tensor& a, const torch::Tensor& b) {
  return ((a.to(torch::kDouble) - b.to(torch::kDouble)).norm() / b.to(torch::kDouble).norm()).item<double>();
}

void feed(ActionProbe& probe, const Planted& planted, int steps, double noise) {
  for (int i = 0; i < steps; ++i) {
    const auto r = planted.next_features(8);
    const auto a = torch::mm(r, planted.j.t()) + noise * torch::randn({8, planted.j.size(0)});
    probe.update(r, a);
  }
}

TEST(ActionProbe, LeastSquaresRecoversPlantedMap) {
  torch::manual_seed(0);
  const Planted planted{torch::randn({7, 24})};
  ActionProbe probe(24, 7, {.solver = ProbeSolver::kRecursiveLeastSquares, .forgetting = 0.999, .ridge = 1e-6});
  feed(probe, planted, 200, 0.01);
  EXPECT_LT(relative_distance(probe.weight(), planted.j), 5e-3);
  EXPECT_LT(probe.last_mse().item<double>(), 1e-3);
}

TEST(ActionProbe, AdamAndSgdConvergeTowardsThePlantedMap) {
  torch::manual_seed(1);
  const Planted planted{torch::randn({3, 12})};
  ActionProbe adam(12, 3, {.solver = ProbeSolver::kAdam, .learning_rate = 3e-2});
  ActionProbe sgd(12, 3, {.solver = ProbeSolver::kSgd, .learning_rate = 0.5});
  feed(adam, planted, 1500, 0.0);
  feed(sgd, planted, 1500, 0.0);
  EXPECT_LT(relative_distance(adam.weight(), planted.j), 0.05);
  EXPECT_LT(relative_distance(sgd.weight(), planted.j), 0.05);
}

TEST(ActionProbe, ForgettingTracksAChangedMap) {
  torch::manual_seed(2);
  ActionProbe probe(10, 2, {.forgetting = 0.8, .ridge = 1e-6});
  feed(probe, Planted{torch::randn({2, 10})}, 50, 0.0);
  const Planted changed{torch::randn({2, 10})};
  feed(probe, changed, 60, 0.0);
  EXPECT_LT(relative_distance(probe.weight(), changed.j), 1e-3);
}

TEST(ActionProbe, StateRoundTripGivesIdenticalUpdates) {
  for (auto solver : {ProbeSolver::kRecursiveLeastSquares, ProbeSolver::kAdam, ProbeSolver::kSgd}) {
    torch::manual_seed(3);
    const Planted planted{torch::randn({4, 16})};
    ActionProbe a(16, 4, {.solver = solver});
    feed(a, planted, 5, 0.1);
    ActionProbe b(16, 4, {.solver = solver});
    b.load_state(a.state());
    const auto r = torch::randn({8, 16}), t = torch::randn({8, 4});
    a.update(r, t);
    b.update(r, t);
    EXPECT_TRUE(torch::equal(a.weight(), b.weight())) << probe_solver_name(solver);
    EXPECT_EQ(a.updates(), b.updates());
  }
}

TEST(ActionProbe, NeverRequiresGradAndDetachesItsInputs) {
  ActionProbe probe(6, 2);
  const auto r = torch::randn({4, 6}).requires_grad_(true);
  probe.update(r * 2, torch::randn({4, 2}));
  EXPECT_FALSE(probe.weight().requires_grad());
  EXPECT_FALSE(r.grad().defined());
}

TEST(ActionProbe, RejectsBadShapesAndOptions) {
  ActionProbe probe(6, 2);
  EXPECT_THROW(probe.update(torch::randn({4, 5}), torch::randn({4, 2})), Error);
  EXPECT_THROW(probe.update(torch::randn({4, 6}), torch::randn({3, 2})), Error);
  EXPECT_THROW(ActionProbe(6, 2, {.forgetting = 1.5}), Error);
  EXPECT_THROW(parse_probe_solver("lbfgs"), Error);
  auto state = probe.state();
  state.erase("probe.s_rr");
  EXPECT_THROW(ActionProbe(6, 2).load_state(state), Error);
}

}  // namespace
}  // namespace fibertune
