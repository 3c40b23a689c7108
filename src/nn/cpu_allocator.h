// A caching allocator for LibTorch's large CPU tensors.
//
// LibTorch has no caching allocator on CPU: every tensor's memory comes from posix_memalign and
// goes back on release. For blocks of tens of MiB glibc then either maps fresh pages (>= 32 MiB)
// or, below that, cannot reuse the freed chunk for the next aligned request of the same size and
// grows the heap; either way each new activation's pages are faulted in and zeroed on first
// touch, ~30 ms per 16 MiB here, before any arithmetic. A training step allocates dozens of such
// tensors with the same sizes every step, so keeping freed blocks for reuse removes the cost.
//
// Blocks of at least kMinCachedBytes are rounded up to whole 2 MiB pages, aligned to 2 MiB and
// advised for transparent huge pages (512x fewer faults the first time); freed blocks wait in
// per-size free lists until reused or until the cache would exceed its limit. Smaller requests
// go to the allocator that was in place before. Thread-safe.
#pragma once

#include <cstddef>
#include <cstdint>

namespace fibertune {

inline constexpr size_t kMinCachedBytes = size_t{1} << 20;

struct CpuCacheStats {
  uint64_t hits = 0;        // large requests served from the cache
  uint64_t misses = 0;      // large requests that needed fresh memory
  size_t cached_bytes = 0;  // freed, kept for reuse
  size_t limit_bytes = 0;   // cached_bytes never exceeds this
};

// Makes the caching allocator LibTorch's CPU allocator (first call) and sets how many freed
// bytes it may keep; 0 picks min(8 GiB, a quarter of physical memory). Tensors allocated before
// keep their own deleters, so installing at any time is safe.
void install_caching_cpu_allocator(size_t limit_bytes = 0);

// Whether install_caching_cpu_allocator has run in this process.
bool caching_cpu_allocator_installed();

CpuCacheStats caching_cpu_allocator_stats();

// Returns every cached block to the system.
void release_cached_cpu_memory();

}  // namespace fibertune
