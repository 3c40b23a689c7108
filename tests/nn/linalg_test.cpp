// The symmetric kernels under the spectral terms: direct OpenBLAS (syrk + syevd) where linked,
// LibTorch's generic ops otherwise; both must agree with an explicit eigen-decomposition.
#include <gtest/gtest.h>

#include "nn/linalg.h"
#include "nn/runtime.h"

namespace fibertune {
namespace {

class GramEighTest : public ::testing::TestWithParam<torch::ScalarType> {};

TEST_P(GramEighTest, BothSidesMatchTheExplicitGramMatrix) {
  torch::manual_seed(3);
  const auto x = torch::randn({7, 12}, GetParam());
  const double tol = GetParam() == torch::kDouble ? 1e-12 : 1e-4;
  for (const bool rows : {true, false}) {
    const auto gram = (rows ? torch::mm(x, x.t()) : torch::mm(x.t(), x)) * 0.5;
    const auto eig = gram_eigh(x, rows, 0.5);
    const int64_t n = rows ? 7 : 12;
    ASSERT_EQ(eig.values.sizes(), torch::IntArrayRef({n}));
    ASSERT_EQ(eig.vectors.sizes(), torch::IntArrayRef({n, n}));
    EXPECT_TRUE(torch::allclose(eig.values, torch::linalg_eigvalsh(gram), tol, tol)) << rows;
    EXPECT_TRUE(torch::allclose(gram_eigvalsh(x, rows, 0.5), eig.values, tol, tol)) << rows;
    // Column i of `vectors` belongs to values[i]: V diag(lambda) V^T rebuilds the matrix and V
    // is orthogonal.
    EXPECT_TRUE(torch::allclose(weighted_outer(eig.vectors, eig.values), gram, tol, tol)) << rows;
    EXPECT_TRUE(torch::allclose(torch::mm(eig.vectors.t(), eig.vectors), torch::eye(n, x.options()), tol, tol)) << rows;
    EXPECT_TRUE(torch::all(eig.values.slice(0, 1) >= eig.values.slice(0, 0, -1)).item<bool>());
  }
}

INSTANTIATE_TEST_SUITE_P(Dtypes, GramEighTest, ::testing::Values(torch::kFloat, torch::kDouble),
                         [](const auto& info) { return std::string(c10::toString(info.param)); });

TEST(Linalg, GramEighAcceptsNonContiguousInput) {
  const auto x = torch::randn({12, 7}, torch::kDouble).t();  // [7, 12], transposed view
  const auto eig = gram_eigh(x, true, 1.0);
  EXPECT_TRUE(torch::allclose(eig.values, torch::linalg_eigvalsh(torch::mm(x, x.t())), 1e-12, 1e-12));
}

TEST(Linalg, WeightedOuterIsQDiagWQTransposed) {
  const auto q = torch::randn({5, 3}, torch::kDouble), w = torch::randn({3}, torch::kDouble);
  EXPECT_TRUE(torch::allclose(weighted_outer(q, w), torch::mm(torch::mm(q, torch::diag(w)), q.t())));
}

TEST(Linalg, SymmetricEighMatchesLibTorch) {
  const auto a = torch::randn({6, 6}, torch::kDouble);
  const auto s = a + a.t();
  const auto eig = symmetric_eigh(s);
  EXPECT_TRUE(torch::allclose(weighted_outer(eig.vectors, eig.values), s, 1e-12, 1e-12));
}

TEST(Linalg, RejectsNonMatrices) {
  EXPECT_ANY_THROW(gram_eigh(torch::randn({2, 3, 4}), true, 1.0));
  EXPECT_ANY_THROW(gram_eigvalsh(torch::randn({4}), true, 1.0));
}

TEST(Runtime, ThreadsFollowTheRequestOrTheHardware) {
  EXPECT_EQ(configure_threads(1), 1);
  EXPECT_EQ(torch::get_num_threads(), 1);
  EXPECT_GE(configure_runtime(0), 1);
  EXPECT_EQ(torch::get_num_threads(), configure_threads(0));
  EXPECT_NE(runtime_summary().find("LibTorch"), std::string::npos);
}

}  // namespace
}  // namespace fibertune
