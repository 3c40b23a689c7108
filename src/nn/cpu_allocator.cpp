#include "nn/cpu_allocator.h"

#include <c10/core/CPUAllocator.h>
#include <torch/version.h>

#include <algorithm>
#include <cstdlib>
#include <cstring>
#include <mutex>
#include <new>
#include <unordered_map>
#include <vector>

#if defined(__linux__)
#include <sys/mman.h>
#include <unistd.h>
#endif

namespace fibertune {
namespace {

constexpr size_t kPageBytes = size_t{2} << 20;  // one transparent huge page on x86-64 and arm64

// LibTorch 2.3 made Allocator::allocate non-const and added the pure virtual copy_data.
#if TORCH_VERSION_MAJOR > 2 || (TORCH_VERSION_MAJOR == 2 && TORCH_VERSION_MINOR >= 3)
#define FIBERTUNE_ALLOCATOR_API_2_3 1
#define FIBERTUNE_ALLOCATE_CONST
#else
#define FIBERTUNE_ALLOCATOR_API_2_3 0
#define FIBERTUNE_ALLOCATE_CONST const
#endif

size_t default_limit() {
  size_t limit = size_t{8} << 30;
#if defined(__linux__)
  const long pages = sysconf(_SC_PHYS_PAGES), page = sysconf(_SC_PAGE_SIZE);
  if (pages > 0 && page > 0) limit = std::min(limit, static_cast<size_t>(pages) * page / 4);
#endif
  return limit;
}

class CachingCpuAllocator final : public c10::Allocator {
 public:
  explicit CachingCpuAllocator(c10::Allocator* fallback) : fallback_(fallback) {}

  // The DataPtr's context is the data pointer itself (what raw_allocate, used by oneDNN and
  // some CPU kernels, requires); the block's size is looked up in live_.
  c10::DataPtr allocate(size_t bytes) FIBERTUNE_ALLOCATE_CONST override {
    if (bytes < kMinCachedBytes) return fallback_->allocate(bytes);
    const size_t rounded = (bytes + kPageBytes - 1) / kPageBytes * kPageBytes;
    void* data = take_cached(rounded);
    if (data == nullptr) data = fresh_block(rounded);
    {
      std::lock_guard<std::mutex> lock(mutex_);
      live_.emplace(data, rounded);
    }
    return {data, data, &give_back, c10::Device(c10::DeviceType::CPU)};
  }

  c10::DeleterFnPtr raw_deleter() const override { return &give_back; }

#if FIBERTUNE_ALLOCATOR_API_2_3
  void copy_data(void* dest, const void* src, size_t count) const override { std::memcpy(dest, src, count); }
#endif

  void set_limit(size_t limit) {
    std::lock_guard<std::mutex> lock(mutex_);
    stats_.limit_bytes = limit;
    trim_locked(limit);
  }

  CpuCacheStats stats() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return stats_;
  }

  void release_all() {
    std::lock_guard<std::mutex> lock(mutex_);
    trim_locked(0);
  }

  // The deleter of every pointer this allocator hands out, through a DataPtr or raw: keep a
  // cached block unless that would exceed the limit; pass a small (fallback) allocation back
  // to the fallback allocator.
  static void give_back(void* data) {
    auto* self = instance();
    {
      std::lock_guard<std::mutex> lock(self->mutex_);
      auto it = self->live_.find(data);
      if (it != self->live_.end()) {
        const size_t bytes = it->second;
        self->live_.erase(it);
        if (self->stats_.cached_bytes + bytes > self->stats_.limit_bytes) {
          std::free(data);
          return;
        }
        self->free_[bytes].push_back(data);
        self->stats_.cached_bytes += bytes;
        return;
      }
    }
    self->fallback_->raw_deleter()(data);
  }

  static CachingCpuAllocator*& instance() {
    static CachingCpuAllocator* allocator = nullptr;  // never destroyed: tensors outlive statics
    return allocator;
  }

 private:
  void* take_cached(size_t bytes) FIBERTUNE_ALLOCATE_CONST {
    std::lock_guard<std::mutex> lock(mutex_);
    auto it = free_.find(bytes);
    if (it == free_.end() || it->second.empty()) {
      ++stats_.misses;
      return nullptr;
    }
    void* data = it->second.back();
    it->second.pop_back();
    stats_.cached_bytes -= bytes;
    ++stats_.hits;
    return data;
  }

  void* fresh_block(size_t bytes) FIBERTUNE_ALLOCATE_CONST {
    void* data = std::aligned_alloc(kPageBytes, bytes);
    if (data == nullptr) {  // the cache may be what holds the memory
      instance()->release_all();
      data = std::aligned_alloc(kPageBytes, bytes);
    }
    if (data == nullptr) {
      TORCH_CHECK(false, "CPU out of memory: could not allocate ", bytes, " bytes");
    }
#if defined(__linux__) && defined(MADV_HUGEPAGE)
    madvise(data, bytes, MADV_HUGEPAGE);  // advisory: without THP the pages stay small
#endif
    return data;
  }

  void trim_locked(size_t limit) {
    for (auto& [bytes, blocks] : free_) {
      while (!blocks.empty() && stats_.cached_bytes > limit) {
        std::free(blocks.back());
        blocks.pop_back();
        stats_.cached_bytes -= bytes;
      }
    }
  }

  c10::Allocator* fallback_;
  mutable std::mutex mutex_;
  mutable CpuCacheStats stats_;
  mutable std::unordered_map<size_t, std::vector<void*>> free_;  // size -> free blocks
  mutable std::unordered_map<void*, size_t> live_;               // handed-out block -> size
};

std::mutex install_mutex;

}  // namespace

void install_caching_cpu_allocator(size_t limit_bytes) {
  std::lock_guard<std::mutex> lock(install_mutex);
  auto*& allocator = CachingCpuAllocator::instance();
  if (allocator == nullptr) {
    allocator = new CachingCpuAllocator(c10::GetCPUAllocator());
    // Priority above LibTorch's default registration, so later default registrations lose.
    c10::SetCPUAllocator(allocator, /*priority=*/100);
  }
  allocator->set_limit(limit_bytes > 0 ? limit_bytes : default_limit());
}

bool caching_cpu_allocator_installed() {
  std::lock_guard<std::mutex> lock(install_mutex);
  return CachingCpuAllocator::instance() != nullptr;
}

CpuCacheStats caching_cpu_allocator_stats() {
  std::lock_guard<std::mutex> lock(install_mutex);
  auto* allocator = CachingCpuAllocator::instance();
  return allocator ? allocator->stats() : CpuCacheStats{};
}

void release_cached_cpu_memory() {
  std::lock_guard<std::mutex> lock(install_mutex);
  if (auto* allocator = CachingCpuAllocator::instance()) allocator->release_all();
}

}  // namespace fibertune
