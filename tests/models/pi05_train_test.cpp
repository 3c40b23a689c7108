// The tiny twin trains: AdamW steps on one fixed batch and one fixed flow draw drive the loss
// down (a fast unit check; the full overfitting run with fresh draws is in pi05_slow_test.cpp).
#include <gtest/gtest.h>

#include "pi05_support.h"

namespace fibertune {
namespace {

TEST(Pi05Train, AdamWStepsReduceTheLossOnAFixedDraw) {
  const auto& ref = testing::pi05_reference();
  auto model = testing::reference_pi05();
  const auto obs = ref.observation();
  const FlowSample sample{ref["in.noise"], ref["in.time"]};
  torch::optim::AdamW opt(model->parameters(), torch::optim::AdamWOptions(3e-3).weight_decay(0.01));
  std::vector<double> losses;
  for (int i = 0; i < 30; ++i) {
    const auto out = model->forward_train(obs, ref["in.actions"], 7, {false}, sample);
    opt.zero_grad();
    out.task_loss.backward();
    opt.step();
    losses.push_back(out.task_loss.item<double>());
  }
  EXPECT_LT(losses.back(), 0.3 * losses.front()) << "loss " << losses.front() << " -> " << losses.back();
}

}  // namespace
}  // namespace fibertune
