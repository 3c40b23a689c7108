#include "nn/runtime.h"

#include <sched.h>
#include <torch/torch.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <string>
#include <thread>
#include <utility>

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

void adopt_idle_wait_policies(char** argv) {
  constexpr std::pair<const char*, const char*> kPolicies[] = {{"OMP_WAIT_POLICY", "PASSIVE"},
                                                               {"OPENBLAS_THREAD_TIMEOUT", "4"}};
  if (std::getenv("FIBERTUNE_LIBRARY_WAITS") != nullptr) return;  // keep the libraries' defaults
  bool changed = false;
  for (const auto& [name, value] : kPolicies) {
    if (std::getenv(name) != nullptr) continue;
    ::setenv(name, value, 0);
    changed = true;
  }
  if (changed) ::execv("/proc/self/exe", argv);  // returns only on failure
}

namespace {

// The "cpu" line of /proc/stat: (idle + iowait, all) jiffies since boot; {0, 0} if unreadable.
std::pair<uint64_t, uint64_t> cpu_jiffies() {
  std::ifstream in("/proc/stat");
  std::string label;
  in >> label;
  if (label != "cpu") return {0, 0};
  uint64_t idle = 0, total = 0, v = 0;
  for (int field = 0; field < 8 && in >> v; ++field) {  // user nice system idle iowait irq softirq steal
    total += v;
    if (field == 3 || field == 4) idle += v;
  }
  return {idle, total};
}

int usable_cpus() {
  cpu_set_t set;
  if (::sched_getaffinity(0, sizeof(set), &set) == 0) return std::max(1, CPU_COUNT(&set));
  return static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
}

}  // namespace

int idle_cores(int sample_ms) {
  const int usable = usable_cpus();
  const auto [idle0, total0] = cpu_jiffies();
  std::this_thread::sleep_for(std::chrono::milliseconds(sample_ms));
  const auto [idle1, total1] = cpu_jiffies();
  const long online = ::sysconf(_SC_NPROCESSORS_ONLN);
  if (total1 <= total0 || online <= 0) return usable;
  const double idle_share = static_cast<double>(idle1 - idle0) / static_cast<double>(total1 - total0);
  return std::clamp(static_cast<int>(std::lround(idle_share * static_cast<double>(online))), 1, usable);
}

int configure_threads(int threads, int blas_threads) {
  if (threads <= 0) {
    threads = idle_cores();
    const int usable = usable_cpus();
    if (threads < usable)
      log_info("threads: ", threads, " (", usable - threads, " of ", usable,
               " cores busy with other work; --threads sets the count)");
  }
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
  return detail::concat("fibertune ", FIBERTUNE_GIT_REVISION, "; LibTorch ", TORCH_VERSION_MAJOR, ".",
                        TORCH_VERSION_MINOR, ".", TORCH_VERSION_PATCH, "; CUDA ",
                        torch::cuda::is_available() ? "available" : "not available", "; direct OpenBLAS kernels ",
                        have_direct_blas() ? "on" : "off", "; threads ", torch::get_num_threads());
}

}  // namespace fibertune
