#include "nn/device.h"

#include <fstream>
#include <sstream>

#include "core/error.h"

#ifdef FIBERTUNE_HAVE_CUDA_MEMORY_STATS
#include <c10/cuda/CUDACachingAllocator.h>
#endif

namespace fibertune {
namespace {

// VmHWM of /proc/self/status in bytes, if readable.
std::optional<uint64_t> process_peak_rss() {
  std::ifstream status("/proc/self/status");
  std::string line;
  while (std::getline(status, line)) {
    if (!line.starts_with("VmHWM:")) continue;
    std::istringstream in(line.substr(6));
    uint64_t kib = 0;
    if (in >> kib) return kib * 1024;
  }
  return std::nullopt;
}

#ifdef FIBERTUNE_HAVE_CUDA_MEMORY_STATS
c10::DeviceIndex index_of(const torch::Device& device) { return device.has_index() ? device.index() : 0; }
#endif

bool reset_process_peak_rss() {
  // ref: proc(5), /proc/[pid]/clear_refs: writing 5 resets the peak resident set size (Linux 4.0+).
  std::ofstream clear("/proc/self/clear_refs");
  clear << "5";
  return static_cast<bool>(clear.flush());
}

}  // namespace

torch::Device parse_device(const std::string& name, const std::string& what, int64_t local_rank) {
  if (name == "cpu") return torch::kCPU;
  check(name == "cuda" || name.starts_with("cuda:"), what, ": expected cpu, cuda or cuda:N, got '", name, "'");
  check(torch::cuda::is_available(), what, ": device '", name,
        "' needs CUDA, which this LibTorch build or this machine does not have");
  const int64_t count = static_cast<int64_t>(torch::cuda::device_count());
  int64_t index = local_rank;
  if (name != "cuda") {
    const std::string digits = name.substr(5);
    check(!digits.empty() && digits.size() < 6 && digits.find_first_not_of("0123456789") == std::string::npos, what,
          ": malformed device '", name, "'");
    index = std::stoll(digits);
  }
  check(index >= 0 && index < count, what, ": device '", name, "' resolves to GPU ", index, ", but there are ", count);
  return {torch::kCUDA, static_cast<c10::DeviceIndex>(index)};
}

void synchronize(const torch::Device& device) {
  if (device.is_cuda()) torch::cuda::synchronize(device.has_index() ? device.index() : -1);
}

void reset_peak_memory(const torch::Device& device) {
  if (device.is_cuda()) {
#ifdef FIBERTUNE_HAVE_CUDA_MEMORY_STATS
    c10::cuda::CUDACachingAllocator::resetPeakStats(index_of(device));
#endif
    return;
  }
  reset_process_peak_rss();
}

std::optional<uint64_t> peak_memory_bytes(const torch::Device& device) {
  if (device.is_cuda()) {
#ifdef FIBERTUNE_HAVE_CUDA_MEMORY_STATS
    // Index 0 of every StatArray is the aggregate over the small and large pools.
    const auto stats = c10::cuda::CUDACachingAllocator::getDeviceStats(index_of(device));
    return static_cast<uint64_t>(stats.allocated_bytes[0].peak);
#else
    return std::nullopt;
#endif
  }
  return process_peak_rss();
}

std::string memory_source(const torch::Device& device) {
  if (device.is_cuda()) {
#ifdef FIBERTUNE_HAVE_CUDA_MEMORY_STATS
    return "cuda caching allocator (peak allocated)";
#else
    return "unavailable (this LibTorch exposes no CUDA allocator statistics to C++)";
#endif
  }
  return process_peak_rss() ? "process peak RSS (VmHWM)" : "unavailable (no /proc/self/status)";
}

}  // namespace fibertune
