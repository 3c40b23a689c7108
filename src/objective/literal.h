// A literal transcription of the paper's formulas, kept beside the production path as its
// reference (tests) and its baseline (`fibertune objective bench`): the explicit d x d filter
// P = W^T (W W^T + eta I)^-1 W, R_pf = R (I - P), the d x d covariance of the B*T residual
// samples, and its full eigen-decomposition (LibTorch's linalg_eigh, differentiated by
// autograd). Never used for training.
#pragma once

#include <torch/torch.h>

#include "objective/adapter.h"
#include "objective/variant.h"

namespace fibertune {

struct LiteralTerms {
  torch::Tensor filter;    // P [d, d]
  torch::Tensor residual;  // R_pf [B, T, d] (R for full-token variants)
  torch::Tensor align;     // L_align, 0-dim (undefined when inactive)
  torch::Tensor rank;      // L_rank, 0-dim (undefined when inactive)
};

// tokens R [B, T, d], teacher Z [B, T, d_t] (already paired), probe weight W [k, d].
LiteralTerms literal_aux_terms(const torch::Tensor& tokens, const torch::Tensor& teacher,
                               const torch::Tensor& probe_weight, double eta, FixedAdapterImpl& adapter,
                               const VariantSpec& spec);

}  // namespace fibertune
