// Process-wide LibTorch settings and the provenance written next to every run's outputs.
#pragma once

#include <string>

namespace fibertune {

// Sets LibTorch's intra-op threads to `threads`, or to the hardware concurrency when
// `threads` <= 0, and OpenBLAS's (when linked directly) to `blas_threads`, or to the same count
// when `blas_threads` <= 0. Returns LibTorch's count in effect.
int configure_threads(int threads = 0, int blas_threads = 0);

// What every fibertune entry point calls first: configure_threads, and the caching CPU
// allocator (nn/cpu_allocator.h) with its default limit, so that freed large tensors are reused
// instead of being faulted in afresh on every step.
int configure_runtime(int threads = 0, int blas_threads = 0);

// One line naming the fibertune version and git revision, LibTorch's version, and whether
// CUDA and the direct OpenBLAS kernels are available.
std::string runtime_summary();

}  // namespace fibertune
