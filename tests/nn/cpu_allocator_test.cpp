// The caching CPU allocator: large blocks are reused, small ones pass through, the limit holds.
#include <gtest/gtest.h>

#include <c10/core/CPUAllocator.h>
#include <torch/torch.h>

#include <cstring>

#include "nn/cpu_allocator.h"

namespace fibertune {
namespace {

class CpuAllocatorTest : public ::testing::Test {
 protected:
  void SetUp() override {
    install_caching_cpu_allocator(size_t{256} << 20);
    release_cached_cpu_memory();
  }
  void TearDown() override { install_caching_cpu_allocator(); }
};

TEST_F(CpuAllocatorTest, ReusesTheBlockOfAFreedLargeTensor) {
  ASSERT_TRUE(caching_cpu_allocator_installed());
  const void* first = nullptr;
  {
    const auto t = torch::ones({1024, 1024});  // 4 MiB
    first = t.data_ptr();
    EXPECT_EQ(reinterpret_cast<uintptr_t>(first) % (size_t{2} << 20), 0u);  // huge-page aligned
  }
  const auto before = caching_cpu_allocator_stats();
  EXPECT_EQ(before.cached_bytes, size_t{4} << 20);
  const auto again = torch::zeros({1024, 1024});
  EXPECT_EQ(again.data_ptr(), first);
  EXPECT_EQ(again.sum().item<double>(), 0.0);  // reused memory is still initialised by the op
  const auto after = caching_cpu_allocator_stats();
  EXPECT_EQ(after.hits, before.hits + 1);
  EXPECT_EQ(after.cached_bytes, 0u);
}

TEST_F(CpuAllocatorTest, SmallTensorsBypassTheCache) {
  const auto misses = caching_cpu_allocator_stats().misses;
  { const auto t = torch::ones({16, 16}); }
  EXPECT_EQ(caching_cpu_allocator_stats().misses, misses);
  EXPECT_EQ(caching_cpu_allocator_stats().cached_bytes, 0u);
}

TEST_F(CpuAllocatorTest, NeverCachesBeyondItsLimit) {
  install_caching_cpu_allocator(size_t{6} << 20);
  {
    const auto a = torch::empty({1024, 1024});  // 4 MiB
    const auto b = torch::empty({1024, 1024});
  }
  const auto stats = caching_cpu_allocator_stats();
  EXPECT_EQ(stats.limit_bytes, size_t{6} << 20);
  EXPECT_EQ(stats.cached_bytes, size_t{4} << 20);  // the second block went back to the system
  release_cached_cpu_memory();
  EXPECT_EQ(caching_cpu_allocator_stats().cached_bytes, 0u);
}

TEST_F(CpuAllocatorTest, ResultsAreUnchanged) {
  torch::manual_seed(0);
  const auto a = torch::randn({700, 600}, torch::kDouble), b = torch::randn({600, 500}, torch::kDouble);
  const auto reference = torch::mm(a, b);
  for (int i = 0; i < 3; ++i) EXPECT_TRUE(torch::equal(torch::mm(a, b), reference));
}

// oneDNN and some CPU kernels allocate through raw_allocate / raw_deallocate, which need the
// DataPtr's context to be its data pointer and a raw deleter (LibTorch asserts on both).
TEST_F(CpuAllocatorTest, RawAllocationsOfEverySizeRoundTrip) {
  c10::Allocator* allocator = c10::GetCPUAllocator();
  for (const size_t bytes : {size_t{64}, size_t{4} << 20, size_t{3} << 20}) {
    void* p = allocator->raw_allocate(bytes);
    ASSERT_NE(p, nullptr);
    std::memset(p, 1, bytes);
    allocator->raw_deallocate(p);
  }
  EXPECT_EQ(caching_cpu_allocator_stats().cached_bytes, size_t{4} << 20);
  void* again = allocator->raw_allocate(size_t{4} << 20);
  EXPECT_EQ(caching_cpu_allocator_stats().cached_bytes, 0u);
  allocator->raw_deallocate(again);
}

TEST_F(CpuAllocatorTest, ConvolutionAndGeluRun) {
  torch::manual_seed(0);
  const auto x = torch::randn({2, 3, 224, 224});
  const auto w = torch::randn({64, 3, 14, 14});
  const auto y = torch::conv2d(x, w, {}, 14);
  EXPECT_EQ(y.sizes(), (std::vector<int64_t>{2, 64, 16, 16}));
  const auto g = torch::gelu(torch::randn({512, 1024}));
  EXPECT_TRUE(torch::isfinite(g).all().item<bool>());
}

}  // namespace
}  // namespace fibertune
