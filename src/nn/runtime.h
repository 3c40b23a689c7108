// Process-wide LibTorch settings and the provenance written next to every run's outputs.
#pragma once

#include <string>

namespace fibertune {

// Sets LibTorch's intra-op threads (and OpenBLAS's, when linked directly) to `threads`, or to
// the hardware concurrency when `threads` <= 0. Returns the count in effect.
int configure_threads(int threads = 0);

// Keeps freed large CPU tensors in the heap for reuse. LibTorch 1.13 has no caching allocator
// on CPU, so with glibc's defaults every tensor of >= 32 MiB is a fresh mmap whose pages are
// faulted in and zeroed on first touch: a [2048, 4096] float32 activation costs ~30 ms before
// any arithmetic, and the objective's backward allocates dozens. Must run before large
// allocations; a no-op off glibc. Returns whether the setting took effect.
bool configure_allocator();

// Both of the above: what every fibertune entry point calls first.
int configure_runtime(int threads = 0);

// One line naming the fibertune version and git revision, LibTorch's version, and whether
// CUDA and the direct OpenBLAS kernels are available.
std::string runtime_summary();

}  // namespace fibertune
