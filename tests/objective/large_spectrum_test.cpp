// Slow: the spectral terms at OpenVLA-OFT's width d = 4096 in float32, where LibTorch 1.13's
// own float32 eigh aborts; both the direct kernel and the guarded LibTorch path must work.
#include <gtest/gtest.h>

#include "nn/linalg.h"
#include "objective/spectral_entropy.h"

namespace fibertune {
namespace {

TEST(LargeSpectrum, CovarianceFormAtWidth4096) {
  torch::manual_seed(0);
  const int64_t n = 4200, d = 4096;  // N > d: the d x d covariance path
  const auto x = (torch::randn({n, d}) * torch::linspace(0.05, 1.0, d)).requires_grad_(true);
  const auto h = spectral_entropy(x);
  h.backward();
  EXPECT_GT(h.item<double>(), 0.5);
  EXPECT_LT(h.item<double>(), 1.0);
  EXPECT_TRUE(torch::isfinite(x.grad()).all().item<bool>());
  const auto values = covariance_spectrum(x.detach());
  EXPECT_NEAR(spectral_entropy_of(values, spectrum_size(n, d)), h.item<double>(), 1e-4);
}

TEST(LargeSpectrum, GuardedLibTorchEighAtWidth4096) {
  torch::manual_seed(1);
  const auto a = torch::randn({4096, 64});
  const auto eig = symmetric_eigh(torch::mm(a, a.t()));
  EXPECT_EQ(eig.values.scalar_type(), torch::kFloat);
  EXPECT_NEAR(eig.values.sum().item<double>(), a.pow(2).sum().item<double>(), 1e-3 * a.pow(2).sum().item<double>());
}

}  // namespace
}  // namespace fibertune
