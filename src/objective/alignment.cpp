#include "objective/alignment.h"

#include "core/error.h"

namespace fibertune {

torch::Tensor centre_tokens(const torch::Tensor& x) {
  check(x.dim() == 3, "token centring: expected [B, T, D], got ", x.sizes());
  return x - x.mean(1, /*keepdim=*/true);
}

torch::Tensor normalise_rows(const torch::Tensor& x) { return x / x.norm(2, -1, /*keepdim=*/true).clamp_min(1e-8); }

torch::Tensor prepare_teacher(const torch::Tensor& teacher) {
  torch::NoGradGuard no_grad;
  return normalise_rows(centre_tokens(teacher));
}

torch::Tensor alignment_loss(const torch::Tensor& adapted, const torch::Tensor& prepared_teacher) {
  check(adapted.sizes() == prepared_teacher.sizes(), "alignment: adapted tokens ", adapted.sizes(),
        " and teacher tokens ", prepared_teacher.sizes(), " must have the same shape");
  const auto y = normalise_rows(centre_tokens(adapted));
  // Both sides are unit rows (or zero), so the dot product is the cosine.
  return -(y * prepared_teacher).sum(-1).mean();
}

}  // namespace fibertune
