// The effective-rank prior (Eq. 7, Appendix A.3): the normalised spectral entropy
//   H_shape(X) = -(sum_i p_i log p_i) / log K,   p_i = lambda_i / sum_j lambda_j,
// of the covariance of the samples X [N, d] (rows; here the B*T residual tokens before g),
// K = min(N - 1, d); L_rank = -H_shape. Scale-free, in [0, 1]: 1 for an isotropic spectrum
// of K equal eigenvalues, 0 when all energy lies on one direction.
//
// Production path: the spectrum is taken from whichever of the d x d covariance X^T X / (N-1)
// and the N x N Gram matrix X X^T / (N-1) is smaller (they share their nonzero eigenvalues),
// and a custom backward applies dH/dX = (2 / (N-1)) X V diag(g) V^T (or the Gram form
// U diag(g) U^T X) directly, with g_i = dH/dlambda_i = -(log p_i + H log K) / (S log K).
// Only eigenvalues enter the loss, so the gradient needs no eigen-gap divisions and is
// well defined for repeated eigenvalues.
//
// Precision: computed in the input's dtype. In float32 negative eigenvalues (round-off of a
// rank-deficient spectrum) are clamped to 0 and contribute 0 log 0 = 0 and no gradient; the
// float32 result matches the float64 reference to ~1e-5 relative on the shapes tested.
#pragma once

#include <torch/torch.h>

namespace fibertune {

// H_shape of samples [N, d] (centred internally over N). Differentiable in `samples`.
// Errors when K = min(N - 1, d) < 2 (a normalised entropy needs at least two directions).
// An all-zero input has no spectrum: the result is 0 with a zero gradient.
torch::Tensor spectral_entropy(const torch::Tensor& samples);

// The covariance eigenvalues of samples [N, d], ascending, negative values clamped to 0;
// no gradient. Returns min(N, d) values (the rest are zero).
torch::Tensor covariance_spectrum(const torch::Tensor& samples);

// H_shape from a spectrum (no gradient), K given explicitly.
double spectral_entropy_of(const torch::Tensor& eigenvalues, int64_t k);

// K = min(N - 1, d) for N samples of d features.
int64_t spectrum_size(int64_t samples, int64_t features);

}  // namespace fibertune
