// Process-wide LibTorch settings and the provenance written next to every run's outputs.
#pragma once

#include <string>

namespace fibertune {

// libgomp and OpenBLAS read how their idle threads wait from the environment once, as they load
// (before main()), and both spin by default: LibTorch's OpenMP team for ~300k iterations after
// every parallel region, OpenBLAS's threads in a sched_yield() loop for ~2^28 cycles after every
// call. On a few cores the two pools then burn the cores the other needs: the pi05 train step of
// tools/fibertune/bench/pi05_mid.json takes 4.7 s on 2 cores with the defaults, 1.2 s without the
// spinning.
// Sets OMP_WAIT_POLICY=PASSIVE and OPENBLAS_THREAD_TIMEOUT=4 (OpenBLAS's shortest) wherever the
// environment does not already set them, and re-executes the program once (/proc/self/exe with
// the same argv) so that the libraries see them. Returns when nothing needed setting, or if the
// exec failed (the program then runs with the libraries' defaults). FIBERTUNE_LIBRARY_WAITS
// (any value) keeps the libraries' defaults.
void adopt_idle_wait_policies(char** argv);

// The cores other work leaves idle: the system's idle share over `sample_ms` (/proc/stat) times
// its online CPUs, rounded, within [1, the CPUs this process may run on].
int idle_cores(int sample_ms = 50);

// Sets LibTorch's intra-op threads to `threads`, or to idle_cores() when `threads` <= 0 (a
// thread more than the idle cores waits at every parallel region for a core another process
// holds: on 2 cores beside one busy process, 2 threads train pi05-tiny ~4x slower than 1), and
// OpenBLAS's (when linked directly) to `blas_threads`, or to the same count when `blas_threads`
// <= 0. Returns LibTorch's count in effect.
int configure_threads(int threads = 0, int blas_threads = 0);

// What every fibertune entry point calls first: configure_threads, and the caching CPU
// allocator (nn/cpu_allocator.h) with its default limit, so that freed large tensors are reused
// instead of being faulted in afresh on every step.
int configure_runtime(int threads = 0, int blas_threads = 0);

// One line naming the fibertune version and git revision, LibTorch's version, and whether
// CUDA and the direct OpenBLAS kernels are available.
std::string runtime_summary();

}  // namespace fibertune
