// The batch fingerprint the trainer logs per step: a pure function of the content, sensitive to
// every field a policy reads.
#include <gtest/gtest.h>

#include <functional>
#include <vector>

#include "data/batch_hash.h"

namespace fibertune {
namespace {

Batch small_batch() {
  torch::manual_seed(3);
  Batch b;
  b.images = torch::rand({2, 1, 3, 4, 4});
  b.image_masks = torch::ones({2, 1}, torch::kBool);
  b.state = torch::randn({2, 5});
  b.actions = torch::randn({2, 3, 5});
  b.action_is_pad = torch::zeros({2, 3}, torch::kBool);
  b.indices = torch::tensor({7, 9}, torch::kLong);
  b.episode_indices = torch::tensor({0, 1}, torch::kLong);
  b.frame_indices = torch::tensor({7, 2}, torch::kLong);
  b.tasks = {"pick the yellow block", "pick the purple block"};
  b.state_dim = 5;
  b.action_dim = 5;
  return b;
}

TEST(BatchHash, EqualContentGivesEqualHashes) {
  const auto a = small_batch(), b = small_batch();
  EXPECT_EQ(batch_hash(a), batch_hash(b));
  // A non-contiguous view of the same values hashes like the contiguous tensor.
  auto c = small_batch();
  c.actions = c.actions.transpose(1, 2).contiguous().transpose(1, 2);
  EXPECT_EQ(batch_hash(c), batch_hash(a));
  EXPECT_EQ(hash_hex(batch_hash(a)).size(), 16u);
  EXPECT_EQ(hash_hex(0xabcULL), "0000000000000abc");
}

TEST(BatchHash, EveryFieldChangesIt) {
  const auto reference = batch_hash(small_batch());
  const std::vector<std::function<void(Batch&)>> edits = {
      [](Batch& b) { b.images[1][0][2][3][3] += 1e-6; },
      [](Batch& b) { b.image_masks[0][0] = false; },
      [](Batch& b) { b.state[0][4] = 0.5; },
      [](Batch& b) { b.actions[1][2][0] = 0.25; },
      [](Batch& b) { b.action_is_pad[1][2] = true; },
      [](Batch& b) { b.indices[0] = 8; },
      [](Batch& b) { b.episode_indices[1] = 2; },
      [](Batch& b) { b.frame_indices[1] = 3; },
      [](Batch& b) { b.tasks[1] = "pick the orange block"; },
      [](Batch& b) { std::swap(b.tasks[0], b.tasks[1]); },
      [](Batch& b) { b.action_dim = 4; },
      [](Batch& b) { b.state = b.state.to(torch::kDouble); },
      [](Batch& b) {
        b.actions = b.actions.reshape({2, 15});
      },
  };
  for (size_t i = 0; i < edits.size(); ++i) {
    auto b = small_batch();
    edits[i](b);
    EXPECT_NE(batch_hash(b), reference) << "edit " << i;
  }
  // The seed chains micro-batches: a step's fingerprint depends on their order.
  const auto first = small_batch();
  auto second = small_batch();
  second.indices[0] = 1;
  EXPECT_NE(batch_hash(second, batch_hash(first)), batch_hash(first, batch_hash(second)));
}

}  // namespace
}  // namespace fibertune
