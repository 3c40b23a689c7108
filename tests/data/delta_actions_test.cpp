// Joint actions as offsets from the state (data/delta_actions.h): the transform and its
// inverse, the offsets' statistics, and the loader's use of both.
#include <gtest/gtest.h>

#include "core/error.h"
#include "data/delta_actions.h"
#include "data/loader.h"
#include "memory_source.h"

namespace fibertune {
namespace {

using testing::action_of;
using testing::MemorySource;
using testing::state_of;

TEST(DeltaActions, OffsetsInTheListedDimensionsAndBack) {
  const auto state = torch::tensor({10.0f, 20.0f, 30.0f});
  const auto chunk = torch::tensor({{11.0f, 5.0f}, {13.0f, 6.0f}, {9.0f, 7.0f}});  // [H = 3, Da = 2]
  const auto delta = to_delta_actions(chunk, state, {0});
  EXPECT_TRUE(torch::equal(delta, torch::tensor({{1.0f, 5.0f}, {3.0f, 6.0f}, {-1.0f, 7.0f}})));
  EXPECT_TRUE(torch::equal(to_absolute_actions(delta, state, {0}), chunk));
  // Batched [B, H, Da] with [B, Ds]; no dimensions: unchanged.
  const auto batch = torch::stack({chunk, chunk + 1}), states = torch::stack({state, state * 2});
  const auto both = to_delta_actions(batch, states, {0, 1});
  EXPECT_TRUE(torch::equal(both[1], chunk + 1 - torch::tensor({20.0f, 40.0f})));
  EXPECT_TRUE(torch::equal(to_delta_actions(chunk, state, {}), chunk));
}

TEST(DeltaActions, DimensionsAreChecked) {
  EXPECT_NO_THROW(check_delta_dims({0, 1}, 2, 3, "k"));
  EXPECT_THROW(check_delta_dims({2}, 2, 3, "k"), Error);  // past the action
  EXPECT_THROW(check_delta_dims({0, 0}, 2, 3, "k"), Error);
  EXPECT_THROW(check_delta_dims({-1}, 2, 3, "k"), Error);
  try {
    check_delta_dims({3}, 4, 3, "data.delta_action_dims");
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("data.delta_action_dims: dimension 3"), std::string::npos) << e.what();
  }
}

TEST(DeltaActions, StatisticsCoverEveryUnpaddedOffset) {
  MemorySource source;  // episodes of 5, 3, 7, 4 and 6 frames
  const int64_t horizon = 4;
  const auto stats = delta_action_stats(source, {1, 3}, "observation.state", "action", horizon, {0});
  // By hand: episodes 1 (frames 5..7) and 3 (frames 15..18), offsets inside the episode only.
  std::vector<torch::Tensor> rows;
  for (const auto& [from, to] : {std::pair<int64_t, int64_t>{5, 8}, {15, 19}})
    for (int64_t t = from; t < to; ++t)
      for (int64_t i = 0; i < horizon && t + i < to; ++i) {
        auto a = action_of(t + i).to(torch::kDouble).clone();
        a[0] -= state_of(t)[0].item<double>();
        rows.push_back(a);
      }
  const auto want = torch::stack(rows);
  EXPECT_EQ(stats.count.item<double>(), static_cast<double>(rows.size()));
  EXPECT_TRUE(torch::allclose(stats.min, std::get<0>(want.min(0))));
  EXPECT_TRUE(torch::allclose(stats.max, std::get<0>(want.max(0))));
  EXPECT_TRUE(torch::allclose(stats.mean, want.mean(0)));
}

TEST(DeltaActions, LoaderNormalisesTheOffsets) {
  LoaderOptions o;
  o.batch_size = 5;
  o.num_workers = 0;
  o.shuffle = false;
  o.image_size = 8;
  o.action_horizon = 3;
  o.max_state_dim = 4;
  o.max_action_dim = 4;
  o.state_norm = NormMode::kIdentity;
  o.action_norm = NormMode::kIdentity;
  o.delta_action_dims = {0};
  Loader loader(std::make_shared<MemorySource>(), o);
  const auto b = *loader.next();  // episode 0: frames 0..4
  for (int64_t t = 0; t < 5; ++t)
    for (int64_t i = 0; i < 3; ++i) {
      const int64_t src = std::min<int64_t>(t + i, 4);
      EXPECT_FLOAT_EQ(b.actions[t][i][0].item<float>(), (action_of(src)[0] - state_of(t)[0]).item<float>());
      EXPECT_FLOAT_EQ(b.actions[t][i][1].item<float>(), action_of(src)[1].item<float>());
    }
  o.delta_action_dims = {3};  // the action has 2 values
  EXPECT_THROW(Loader(std::make_shared<MemorySource>(), o), Error);
}

}  // namespace
}  // namespace fibertune
