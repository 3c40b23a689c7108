// The production path against the float64 reference vectors, in float64 and float32.
#include <gtest/gtest.h>

#include "diagnostics/similarity.h"
#include "objective/alignment.h"
#include "objective/literal.h"
#include "objective/objective.h"
#include "reference.h"

namespace fibertune {
namespace {

using testing::load_reference;
using testing::relative_error;

struct Case {
  std::string file;
  torch::ScalarType dtype;
  double value_tol, grad_tol;
};

void PrintTo(const Case& c, std::ostream* os) {
  *os << c.file << (c.dtype == torch::kDouble ? " float64" : " float32");
}

class ReferenceVectors : public ::testing::TestWithParam<Case> {};

torch::Tensor grad_of(const torch::Tensor& loss, const torch::Tensor& x) {
  return torch::autograd::grad({loss}, {x}, {}, /*retain_graph=*/true)[0];
}

TEST_P(ReferenceVectors, ProductionPathMatches) {
  const auto& c = GetParam();
  const auto ref = load_reference(c.file);
  auto adapter = testing::reference_adapter(ref, c.dtype);
  const auto tokens = ref["in.tokens"].to(c.dtype).requires_grad_(true);
  const auto teacher = ref["in.teacher"].to(c.dtype);
  const RidgeFilter filter(ref["in.probe_W"].to(c.dtype), ref.eta);
  const auto prepared = prepare_teacher(teacher);

  const auto terms = aux_losses(tokens, prepared, &filter, adapter.get(), variant_spec(Variant::kFiberTune));
  const auto full = aux_losses(tokens, prepared, nullptr, adapter.get(), variant_spec(Variant::kFullTokenAlign));

  EXPECT_LE(relative_error(filter.explicit_matrix(), ref["out.P"]), c.value_tol);
  EXPECT_LE(relative_error(terms.residual, ref["out.residual"]), c.value_tol);
  EXPECT_LE(relative_error(terms.align, ref["out.align_loss"]), c.value_tol);
  EXPECT_LE(relative_error(terms.rank, ref["out.rank_loss"]), c.value_tol);
  EXPECT_LE(relative_error(full.align, ref["out.full_token_align_loss"]), c.value_tol);
  EXPECT_LE(relative_error(grad_of(terms.align, tokens), ref["out.grad_align"]), c.grad_tol);
  EXPECT_LE(relative_error(grad_of(terms.rank, tokens), ref["out.grad_rank"]), c.grad_tol);
  EXPECT_LE(relative_error(grad_of(full.align, tokens), ref["out.grad_full_token_align"]), c.grad_tol);

  const int64_t d = tokens.size(2);
  const auto samples = terms.residual.detach().reshape({-1, d});
  const auto teacher_samples = teacher.reshape({-1, teacher.size(2)});
  const double pr = ref["out.residual_participation_ratio"].item<double>();
  const double cka = ref["out.residual_linear_cka"].item<double>();
  EXPECT_NEAR(participation_ratio(samples), pr, c.value_tol * pr);
  EXPECT_NEAR(linear_cka(samples, teacher_samples), cka, c.value_tol * cka);
}

INSTANTIATE_TEST_SUITE_P(
    Files, ReferenceVectors,
    ::testing::Values(Case{"small", torch::kDouble, 1e-9, 1e-7}, Case{"medium", torch::kDouble, 1e-9, 1e-7},
                      Case{"wide", torch::kDouble, 1e-9, 1e-7}, Case{"small", torch::kFloat, 1e-4, 1e-3},
                      Case{"medium", torch::kFloat, 1e-4, 1e-3}, Case{"wide", torch::kFloat, 1e-4, 1e-3}),
    [](const auto& info) { return info.param.file + (info.param.dtype == torch::kDouble ? "_f64" : "_f32"); });

// The literal transcription (the bench's baseline) must agree with the same ground truth.
TEST(LiteralPath, MatchesReferenceVectors) {
  for (const std::string file : {"small", "medium", "wide"}) {
    const auto ref = load_reference(file);
    auto adapter = testing::reference_adapter(ref, torch::kDouble);
    const auto tokens = ref["in.tokens"].clone().requires_grad_(true);
    const auto l = literal_aux_terms(tokens, ref["in.teacher"], ref["in.probe_W"], ref.eta, *adapter,
                                     variant_spec(Variant::kFiberTune));
    EXPECT_LE(relative_error(l.filter, ref["out.P"]), 1e-9) << file;
    EXPECT_LE(relative_error(l.align, ref["out.align_loss"]), 1e-9) << file;
    EXPECT_LE(relative_error(l.rank, ref["out.rank_loss"]), 1e-9) << file;
    EXPECT_LE(relative_error(grad_of(l.rank, tokens), ref["out.grad_rank"]), 1e-7) << file;
    EXPECT_LE(relative_error(grad_of(l.align, tokens), ref["out.grad_align"]), 1e-7) << file;
  }
}

}  // namespace
}  // namespace fibertune
