// Representation diagnostics (Section 4.4, Appendix B.6) on sample matrices [N, D]:
// linear CKA between two spaces and the participation-ratio effective rank of a covariance.
#pragma once

#include <torch/torch.h>

namespace fibertune {

// Linear CKA (Kornblith et al. 2019) of x [N, p] and y [N, q], both centred over N:
//   ||X^T Y||_F^2 / (||X^T X||_F ||Y^T Y||_F),
// evaluated in whichever of the feature (p x q) or sample (N x N) forms is cheaper.
// In [0, 1]; 0 when either side has no variance.
double linear_cka(const torch::Tensor& x, const torch::Tensor& y);

// d_eff = (sum lambda)^2 / sum lambda^2 of the covariance of x [N, d] (centred over N);
// computed as tr(C)^2 / ||C||_F^2 without an eigen-decomposition. In [1, min(N - 1, d)];
// 0 when x has no variance.
double participation_ratio(const torch::Tensor& x);

}  // namespace fibertune
