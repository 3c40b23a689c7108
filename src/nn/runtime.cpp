#include "nn/runtime.h"

#include <torch/torch.h>

#include <thread>

#include "core/log.h"
#include "nn/cpu_allocator.h"
#include "nn/linalg.h"

#if FIBERTUNE_HAVE_OPENBLAS
extern "C" void openblas_set_num_threads(int);
#endif

#ifndef FIBERTUNE_GIT_REVISION
#define FIBERTUNE_GIT_REVISION "unknown"
#endif

namespace fibertune {

int configure_threads(int threads, int blas_threads) {
  if (threads <= 0) threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  if (blas_threads <= 0) blas_threads = threads;
  torch::set_num_threads(threads);
#if FIBERTUNE_HAVE_OPENBLAS
  openblas_set_num_threads(blas_threads);
#endif
  log_debug("threads: ", threads, " (BLAS ", blas_threads, ")");
  return threads;
}

int configure_runtime(int threads, int blas_threads) {
  install_caching_cpu_allocator();
  return configure_threads(threads, blas_threads);
}

std::string runtime_summary() {
  return detail::concat("fibertune ", FIBERTUNE_GIT_REVISION, "; LibTorch ", TORCH_VERSION_MAJOR,
                        ".", TORCH_VERSION_MINOR, ".", TORCH_VERSION_PATCH,
                        "; CUDA ", torch::cuda::is_available() ? "available" : "not available",
                        "; direct OpenBLAS kernels ", have_direct_blas() ? "on" : "off",
                        "; threads ", torch::get_num_threads());
}

}  // namespace fibertune
