// Teacher-conditioned alignment (Eq. 6, Appendix A.2):
//   Y = norm(C_T g(R_pf)),  Z~ = norm(C_T Z),  L_align = -mean_{b,t} cos(Y_bt, Z~_bt)
// C_T subtracts each sample's mean over its T tokens, so the cosine compares token-relative
// structure rather than the direction shared by all tokens.
#pragma once

#include <torch/torch.h>

namespace fibertune {

// C_T: x [B, T, D] minus its per-sample token mean.
torch::Tensor centre_tokens(const torch::Tensor& x);

// Row normalisation over the last axis: x / max(||x||, 1e-8).
torch::Tensor normalise_rows(const torch::Tensor& x);

// Z~ = norm(C_T Z) for teacher tokens Z [B, T, d_t]; compute once per batch.
torch::Tensor prepare_teacher(const torch::Tensor& teacher);

// L_align from adapter outputs g(.) [B, T, d_t] and a prepared teacher [B, T, d_t].
// Returns a 0-dim tensor.
torch::Tensor alignment_loss(const torch::Tensor& adapted, const torch::Tensor& prepared_teacher);

}  // namespace fibertune
