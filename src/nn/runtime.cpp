#include "nn/runtime.h"

#include <torch/torch.h>

#include <thread>

#if defined(__GLIBC__)
#include <malloc.h>
#endif

#include "core/log.h"
#include "nn/linalg.h"

#if FIBERTUNE_HAVE_OPENBLAS
extern "C" void openblas_set_num_threads(int);
#endif

#ifndef FIBERTUNE_GIT_REVISION
#define FIBERTUNE_GIT_REVISION "unknown"
#endif

namespace fibertune {

int configure_threads(int threads) {
  if (threads <= 0) threads = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  torch::set_num_threads(threads);
#if FIBERTUNE_HAVE_OPENBLAS
  openblas_set_num_threads(threads);
#endif
  log_debug("threads: ", threads);
  return threads;
}

bool configure_allocator() {
#if defined(__GLIBC__)
  // Serve every size from the heap (glibc falls back to mmap only if the heap cannot grow) and
  // return memory to the OS only when over 1 GiB sits free at the top.
  const bool ok = mallopt(M_MMAP_MAX, 0) == 1 && mallopt(M_TRIM_THRESHOLD, 1 << 30) == 1;
  log_debug("allocator: large blocks reused from the heap: ", ok ? "yes" : "no");
  return ok;
#else
  return false;
#endif
}

int configure_runtime(int threads) {
  configure_allocator();
  return configure_threads(threads);
}

std::string runtime_summary() {
  return detail::concat("fibertune ", FIBERTUNE_GIT_REVISION, "; LibTorch ", TORCH_VERSION_MAJOR,
                        ".", TORCH_VERSION_MINOR, ".", TORCH_VERSION_PATCH,
                        "; CUDA ", torch::cuda::is_available() ? "available" : "not available",
                        "; direct OpenBLAS kernels ", have_direct_blas() ? "on" : "off",
                        "; threads ", torch::get_num_threads());
}

}  // namespace fibertune
