// The paper's representation diagnostics for a set of samples (Section 4.4, Appendix B.6):
// a diagnostic probe refit for analysis (separate from the online probe), the residual of the
// tokens under that probe's ridge filter, and its teacher CKA and effective rank.
//
// With `folds` >= 2 the probe is cross-fit: samples are split into contiguous folds (adjacent
// frames of one episode stay together, so a fold's probe never sees its near-duplicates), each
// fold's residual is formed by the probe fitted on the other folds, and probe_r2 is the
// held-out R^2. With folds = 1 the probe is fitted in-sample (the paper's OFT protocol).
#pragma once

#include <torch/torch.h>

#include <cstdint>

namespace fibertune {

// How the diagnostic probe's ridge is scaled. The paper does not fix it; relative keeps the
// probe's shrinkage independent of the feature scale, absolute matches a fixed delta.
enum class RidgeScale {
  kRelative,  // delta = ridge * tr(S_rr) / d
  kAbsolute,  // delta = ridge
};

struct DiagnosticOptions {
  int64_t folds = 4;
  double eta = 1e-4;    // ridge of the filter built from each fold's probe (Eq. 5)
  double ridge = 1e-3;  // probe regularisation (see ridge_scale)
  RidgeScale ridge_scale = RidgeScale::kRelative;
};

struct Diagnostics {
  double residual_cka = 0;               // linear CKA(R_pf, teacher) over the N*T token samples
  double residual_effective_rank = 0;    // participation ratio of cov(R_pf)
  double full_token_cka = 0;             // linear CKA(R, teacher), for contrast
  double full_token_effective_rank = 0;  // participation ratio of cov(R)
  double h_shape = 0;                    // normalised spectral entropy of cov(R_pf)
  double probe_r2 = 0;                   // probe R^2 on the held-out folds (in-sample if folds = 1)
};

// tokens [N, T, d], teacher [N, T, d_t] (paired), actions [N, k].
Diagnostics compute_diagnostics(const torch::Tensor& tokens, const torch::Tensor& teacher, const torch::Tensor& actions,
                                const DiagnosticOptions& options = {});

// No-bias ridge probe W [k, d] fitted to pooled [n, d] -> targets [n, k] in float64, with
// S_rr + delta I for S_rr = pooled^T pooled and delta from `ridge` under `scale`.
torch::Tensor fit_ridge_probe(const torch::Tensor& pooled, const torch::Tensor& targets, double ridge,
                              RidgeScale scale = RidgeScale::kRelative);

// Linear decodability of a label (e.g. the block colour) from features [N, d]: a ridge
// classifier (one-hot targets, centred features, argmax), cross-fit over `folds` contiguous
// folds like the probe above, so frames of one episode stay in one fold. labels [N] int64 in
// [0, C); rows with a negative label are left out. Returns the held-out accuracy in [0, 1] and
// the majority-class rate of the same rows (the chance level it must beat).
struct Decodability {
  double accuracy = 0;
  double chance = 0;
  int64_t samples = 0;
};
Decodability linear_decodability(const torch::Tensor& features, const torch::Tensor& labels, int64_t folds,
                                 double ridge = 1e-3, RidgeScale scale = RidgeScale::kRelative);

}  // namespace fibertune
