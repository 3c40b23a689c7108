// Symmetric linear-algebra kernels for the spectral terms (the rank prior, the diagnostics).
//
// On CPU with OpenBLAS these call CBLAS syrk (half the FLOPs of a GEMM for X^T X) and LAPACK
// syevd directly; elsewhere (CUDA, or no OpenBLAS at build time) they use LibTorch's generic
// ops. Calling syevd ourselves also sidesteps a LibTorch 1.13 bug: its float32 workspace query
// rounds the size through a float, so linalg_eigh aborts inside LAPACK for n >= ~4096.
#pragma once

#include <torch/torch.h>

namespace fibertune {

struct SymmetricEigen {
  torch::Tensor values;   // [n], ascending
  torch::Tensor vectors;  // [n, n], column i is the eigenvector of values[i]
};

// Eigen-decomposition of the scaled Gram matrix of X [N, D] without materialising the other
// side: `rows` = true decomposes scale * X X^T [N, N], false decomposes scale * X^T X [D, D].
// No autograd: callers that need gradients write their own backward (see spectral_entropy).
SymmetricEigen gram_eigh(const torch::Tensor& x, bool rows, double scale);

// Eigenvalues only (ascending) of the same matrix; cheaper than gram_eigh.
torch::Tensor gram_eigvalsh(const torch::Tensor& x, bool rows, double scale);

// Q diag(w) Q^T for Q [n, m], w [m]: a symmetric [n, n] product.
torch::Tensor weighted_outer(const torch::Tensor& q, const torch::Tensor& w);

// Eigen-decomposition of a symmetric matrix A [n, n] (LibTorch's linalg_eigh, with a float64
// detour where LibTorch 1.13's float32 CPU path would abort).
SymmetricEigen symmetric_eigh(const torch::Tensor& a);

// True when the direct OpenBLAS kernels were compiled in.
bool have_direct_blas();

}  // namespace fibertune
