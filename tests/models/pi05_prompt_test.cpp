// The pi0.5 prompt: exact strings, the digitize bins at and around every edge, and tokenised
// batches (padding, truncation, mask) with the tiny SentencePiece model.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <filesystem>
#include <limits>
#include <string>
#include <vector>

#include "core/error.h"
#include "models/pi05_prompt.h"
#include "support/test_support.h"

namespace fibertune {
namespace {

using testing::error_of;

const std::filesystem::path kTinyModel =
    std::filesystem::path(FIBERTUNE_TEST_DATA_DIR) / ".." / ".." / "assets" / "tokenizer" / "tiny.model";

// A [L] int64 tensor as ids.
std::vector<int> ids_of(const torch::Tensor& t) {
  const auto c = t.contiguous();
  return std::vector<int>(c.data_ptr<int64_t>(), c.data_ptr<int64_t>() + c.numel());
}

TEST(Pi05Prompt, CleanTask) {
  EXPECT_EQ(clean_task("  pick_up the\nRed block \t\n"), "pick up the Red block");  // no lowercasing
  EXPECT_EQ(clean_task("a\n\nb"), "a  b");
  EXPECT_EQ(clean_task("\n_x_\n"), " x ");  // strip runs before the replacements
  EXPECT_EQ(clean_task(""), "");
}

TEST(Pi05Prompt, ExactString) {
  EXPECT_EQ(pi05_prompt("pick_up the cube", {0, 128, 255, -1}),
            "Task: pick up the cube, State: 0 128 255 -1;\nAction: ");
  EXPECT_EQ(pi05_prompt("x", {}), "Task: x, State: ;\nAction: ");
}

TEST(Pi05Prompt, BinEdges) {
  const double inf = std::numeric_limits<double>::infinity();
  for (int k = 0; k < 256; ++k) {
    const double edge = -1.0 + k / 128.0;
    EXPECT_EQ(state_bin(edge), k) << edge;
    EXPECT_EQ(state_bin(std::nextafter(edge, -inf)), k - 1) << edge;
    EXPECT_EQ(state_bin(edge + 0.5 / 128.0), k) << edge;
  }
  EXPECT_EQ(state_bin(1.0), 255);
  EXPECT_EQ(state_bin(7.5), 255);
  EXPECT_EQ(state_bin(-1.5), -1);
  EXPECT_EQ(state_bin(inf), 255);
  EXPECT_EQ(state_bin(-inf), -1);
  EXPECT_EQ(state_bin(std::nan("")), 255);
  // floor((s + 1) * 128) rounds s + 1 to 1 for tiny negative s; digitize compares exactly.
  EXPECT_EQ(state_bin(-1e-30), 127);
  EXPECT_EQ(state_bin(0.0), 128);
  // A float32 state is compared at its exact value.
  const auto bins = discretize_state(torch::tensor({-1.0f, -0.99999994f, 0.9921875f, 0.99218744f}));
  EXPECT_EQ(bins, (std::vector<int>{0, 0, 255, 254}));
  EXPECT_NE(error_of([] { discretize_state(torch::zeros({2, 3})); }).find("float [D]"), std::string::npos);
}

class Pi05TokensTest : public ::testing::Test {
 protected:
  void SetUp() override {
    if (!Tokenizer::available()) GTEST_SKIP() << "this build has no SentencePiece (libsentencepiece-dev)";
    tok_ = std::make_unique<Tokenizer>(Tokenizer::load(kTinyModel));
  }
  std::unique_ptr<Tokenizer> tok_;
};

TEST_F(Pi05TokensTest, PaddedBatch) {
  const std::vector<std::string> tasks = {"pick_up the cube", "open the top drawer of the cabinet"};
  const auto state = torch::tensor({{-1.0f, 0.0f, 0.999f}, {0.5f, -2.0f, 0.25f}});
  Pi05PromptOptions options;
  options.max_length = 48;
  const auto out = tokenize_pi05_prompts(*tok_, tasks, state, options);
  ASSERT_EQ(out.tokens.sizes(), (std::vector<int64_t>{2, 48}));
  EXPECT_EQ(out.tokens.scalar_type(), torch::kLong);
  EXPECT_EQ(out.mask.scalar_type(), torch::kBool);
  const std::vector<std::string> prompts = {"Task: pick up the cube, State: 0 128 255;\nAction: ",
                                            "Task: open the top drawer of the cabinet, State: 192 -1 160;\nAction: "};
  for (int b = 0; b < 2; ++b) {
    const auto ids = tok_->encode(prompts[b], true);
    ASSERT_LT(ids.size(), 48u);
    const auto n = static_cast<int64_t>(ids.size());
    EXPECT_EQ(out.mask[b].sum().item<int64_t>(), n);
    EXPECT_TRUE(out.mask[b].slice(0, 0, n).all().item<bool>());
    EXPECT_EQ(ids_of(out.tokens[b].slice(0, 0, n)), ids) << "row " << b;
    EXPECT_EQ(out.tokens[b][0].item<int64_t>(), tok_->bos_id());
    EXPECT_TRUE((out.tokens[b].slice(0, n) == 0).all().item<bool>());  // pad id 0
    EXPECT_EQ(tok_->decode(ids_of(out.tokens[b].slice(0, 0, n))), prompts[b]);
  }
}

TEST_F(Pi05TokensTest, TruncatesToMaxLength) {
  const auto state = torch::zeros({1, 32});
  Pi05PromptOptions options;
  options.max_length = 10;
  const auto out = tokenize_pi05_prompts(*tok_, {"put the bowl on the plate"}, state, options);
  const auto ids = tok_->encode(pi05_prompt("put the bowl on the plate", std::vector<int>(32, 128)), true);
  ASSERT_GT(ids.size(), 10u);
  EXPECT_TRUE(out.mask.all().item<bool>());
  EXPECT_EQ(ids_of(out.tokens[0]), std::vector<int>(ids.begin(), ids.begin() + 10));
}

TEST_F(Pi05TokensTest, WithoutDiscreteState) {
  Pi05PromptOptions options;
  options.discrete_state = false;
  options.max_length = 16;
  const auto out = tokenize_pi05_prompts(*tok_, {"lift_the block"}, torch::Tensor(), options);
  auto ids = tok_->encode("lift the block", true);
  ids.push_back(14);  // encode("\n") on its own: the newline byte piece
  ASSERT_EQ(tok_->encode("\n", false), (std::vector<int>{14}));
  const auto n = static_cast<int64_t>(ids.size());
  EXPECT_EQ(ids_of(out.tokens[0].slice(0, 0, n)), ids);
  EXPECT_EQ(out.mask[0].sum().item<int64_t>(), n);
}

TEST_F(Pi05TokensTest, Errors) {
  EXPECT_NE(error_of([&] {
              tokenize_pi05_prompts(*tok_, {"a", "b"}, torch::zeros({3, 4}));
            }).find("[B, D] with B = 2"),
            std::string::npos);
  Pi05PromptOptions options;
  options.max_length = 0;
  EXPECT_NE(error_of([&] {
              tokenize_pi05_prompts(*tok_, {"a"}, torch::zeros({1, 4}), options);
            }).find("max_length"),
            std::string::npos);
}

}  // namespace
}  // namespace fibertune
