#include "objective/literal.h"

#include <cmath>

#include "nn/linalg.h"

namespace fibertune {

LiteralTerms literal_aux_terms(const torch::Tensor& tokens, const torch::Tensor& teacher,
                               const torch::Tensor& probe_weight, double eta, FixedAdapterImpl& adapter,
                               const VariantSpec& spec) {
  LiteralTerms out;
  const int64_t b = tokens.size(0), t = tokens.size(1), d = tokens.size(2);
  const auto w = probe_weight.detach();
  const auto eye_k = torch::eye(w.size(0), w.options());
  out.filter = torch::mm(torch::mm(w.t(), torch::inverse(torch::mm(w, w.t()) + eta * eye_k)), w);
  const auto eye_d = torch::eye(d, w.options());
  out.residual = spec.filter ? torch::matmul(tokens, eye_d - out.filter) : tokens;

  if (spec.align) {
    // Y = norm(C_T g(R_pf)), Z~ = norm(C_T Z), L_align = -mean cos(Y, Z~)
    auto y = adapter.forward(out.residual);
    y = y - y.mean(1, true);
    auto z = teacher - teacher.mean(1, true);
    y = y / y.norm(2, -1, true).clamp_min(1e-8);
    z = z / z.norm(2, -1, true).clamp_min(1e-8);
    out.align = -(y * z).sum(-1).mean();
  }
  if (spec.rank) {
    // C = X^T X / (N - 1) over the N = B*T centred samples; p_i = lambda_i / sum lambda;
    // H = -sum p log p / log K, K = min(N - 1, d); L_rank = -H.
    const int64_t n = b * t;
    auto x = out.residual.reshape({n, d});
    x = x - x.mean(0, true);
    const auto cov = torch::mm(x.t(), x) / static_cast<double>(n - 1);
    const auto lambda = symmetric_eigh(cov).values.clamp_min(0);
    const auto p = lambda / lambda.sum();
    const auto plogp = torch::where(p > 0, p * torch::where(p > 0, p, torch::ones_like(p)).log(), torch::zeros_like(p));
    const double log_k = std::log(static_cast<double>(std::min(n - 1, d)));
    out.rank = plogp.sum() / log_k;  // = -H
  }
  return out;
}

}  // namespace fibertune
