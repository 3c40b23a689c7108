#include "nn/linalg.h"

#include <limits>
#include <vector>

#include "core/error.h"

#if FIBERTUNE_HAVE_OPENBLAS
#include <cblas.h>
extern "C" {
// LAPACK's symmetric divide-and-conquer eigensolver (column-major, Fortran ABI).
void ssyevd_(const char* jobz, const char* uplo, const int* n, float* a, const int* lda, float* w, float* work,
             const int* lwork, int* iwork, const int* liwork, int* info);
void dsyevd_(const char* jobz, const char* uplo, const int* n, double* a, const int* lda, double* w, double* work,
             const int* lwork, int* iwork, const int* liwork, int* info);
}
#endif

namespace fibertune {
namespace {

bool use_direct(const torch::Tensor& x) {
#if FIBERTUNE_HAVE_OPENBLAS
  return x.device().is_cpu() && (x.scalar_type() == torch::kFloat || x.scalar_type() == torch::kDouble);
#else
  (void)x;
  return false;
#endif
}

#if FIBERTUNE_HAVE_OPENBLAS

// scale * X X^T (rows) or scale * X^T X into the upper triangle of a row-major [n, n] matrix;
// the lower triangle is left unset (syevd reads one triangle only).
template <typename T>
torch::Tensor syrk_upper(const torch::Tensor& x, bool rows, double scale) {
  const auto xc = x.contiguous();
  const int64_t samples = xc.size(0), features = xc.size(1);
  const int64_t n = rows ? samples : features;
  const int64_t k = rows ? features : samples;
  auto out = torch::empty({n, n}, xc.options());  // syrk fills the upper triangle
  const auto trans = rows ? CblasNoTrans : CblasTrans;
  if constexpr (std::is_same_v<T, float>) {
    cblas_ssyrk(CblasRowMajor, CblasUpper, trans, n, k, static_cast<float>(scale), xc.data_ptr<float>(), features, 0.0f,
                out.data_ptr<float>(), n);
  } else {
    cblas_dsyrk(CblasRowMajor, CblasUpper, trans, n, k, scale, xc.data_ptr<double>(), features, 0.0,
                out.data_ptr<double>(), n);
  }
  return out;
}

// syevd on a row-major matrix whose upper triangle holds the data. Row-major upper is
// column-major lower, hence uplo = 'L'. Workspace sizes are LAPACK's documented minima,
// computed in integers (the query LibTorch 1.13 relies on loses them through a float).
template <typename T>
SymmetricEigen syevd_upper(torch::Tensor a, bool want_vectors) {
  const int64_t n64 = a.size(0);
  check(n64 <= 30000, "symmetric eigen-decomposition: n = ", n64, " exceeds the 32-bit LAPACK workspace");
  const int n = static_cast<int>(n64);
  const char jobz = want_vectors ? 'V' : 'N';
  const char uplo = 'L';
  const int lwork = want_vectors ? 1 + 6 * n + 2 * n * n : 2 * n + 1;
  const int liwork = want_vectors ? 3 + 5 * n : 1;
  std::vector<T> work(static_cast<size_t>(std::max(lwork, 1)));
  std::vector<int> iwork(static_cast<size_t>(std::max(liwork, 1)));
  auto w = torch::empty({n64}, a.options());
  int info = 0;
  if constexpr (std::is_same_v<T, float>) {
    ssyevd_(&jobz, &uplo, &n, a.data_ptr<float>(), &n, w.data_ptr<float>(), work.data(), &lwork, iwork.data(), &liwork,
            &info);
  } else {
    dsyevd_(&jobz, &uplo, &n, a.data_ptr<double>(), &n, w.data_ptr<double>(), work.data(), &lwork, iwork.data(),
            &liwork, &info);
  }
  check(info == 0, "symmetric eigen-decomposition (LAPACK syevd, n = ", n, ") failed: info = ", info);
  // Column-major eigenvectors read row-major are the transpose: row i holds vector i.
  return {w, want_vectors ? a.t() : torch::Tensor()};
}

SymmetricEigen direct_gram_eigh(const torch::Tensor& x, bool rows, double scale, bool vectors) {
  if (x.scalar_type() == torch::kFloat) return syevd_upper<float>(syrk_upper<float>(x, rows, scale), vectors);
  return syevd_upper<double>(syrk_upper<double>(x, rows, scale), vectors);
}

#endif  // FIBERTUNE_HAVE_OPENBLAS

torch::Tensor torch_gram(const torch::Tensor& x, bool rows, double scale) {
  return (rows ? torch::mm(x, x.t()) : torch::mm(x.t(), x)) * scale;
}

}  // namespace

bool have_direct_blas() {
#if FIBERTUNE_HAVE_OPENBLAS
  return true;
#else
  return false;
#endif
}

SymmetricEigen symmetric_eigh(const torch::Tensor& a) {
  // ref: LibTorch 1.13 float32 CPU syevd workspace bug (see header); float64 is unaffected.
  const bool affected =
      TORCH_VERSION_MAJOR < 2 && a.device().is_cpu() && a.scalar_type() == torch::kFloat && a.size(0) >= 4096;
  if (affected) {
    auto [values, vectors] = torch::linalg_eigh(a.to(torch::kDouble));
    return {values.to(a.scalar_type()), vectors.to(a.scalar_type())};
  }
  auto [values, vectors] = torch::linalg_eigh(a);
  return {values, vectors};
}

SymmetricEigen gram_eigh(const torch::Tensor& x, bool rows, double scale) {
  check(x.dim() == 2, "gram_eigh: expected a matrix [N, D], got ", x.dim(), " dimensions");
  torch::NoGradGuard no_grad;
#if FIBERTUNE_HAVE_OPENBLAS
  if (use_direct(x)) return direct_gram_eigh(x, rows, scale, /*vectors=*/true);
#endif
  return symmetric_eigh(torch_gram(x, rows, scale));
}

torch::Tensor gram_eigvalsh(const torch::Tensor& x, bool rows, double scale) {
  check(x.dim() == 2, "gram_eigvalsh: expected a matrix [N, D], got ", x.dim(), " dimensions");
  torch::NoGradGuard no_grad;
#if FIBERTUNE_HAVE_OPENBLAS
  if (use_direct(x)) return direct_gram_eigh(x, rows, scale, /*vectors=*/false).values;
#endif
  auto g = torch_gram(x, rows, scale);
  if (TORCH_VERSION_MAJOR < 2 && g.device().is_cpu() && g.scalar_type() == torch::kFloat && g.size(0) >= 4096)
    return torch::linalg_eigvalsh(g.to(torch::kDouble)).to(torch::kFloat);
  return torch::linalg_eigvalsh(g);
}

torch::Tensor weighted_outer(const torch::Tensor& q, const torch::Tensor& w) {
  return torch::mm(q * w.unsqueeze(0), q.t());
}

}  // namespace fibertune
