// Seeded random initialisation of LibTorch modules, whose constructors draw from LibTorch's
// default CPU generator.
#pragma once

#include <ATen/CPUGeneratorImpl.h>
#include <torch/torch.h>

#include <cstdint>
#include <mutex>

namespace fibertune {

// Seeds the default CPU generator for its lifetime and restores the previous state after (also
// on a throw), so a module built inside is a function of `seed` alone and the caller's random
// stream is left as it was. The generator is process-wide: use it while one thread builds
// models (make_policy and make_teacher run once, before any worker thread draws from it). The
// generator's mutex is held only while its state is read or written, since construction itself
// locks it for every draw.
class SeededDefaultGenerator {
 public:
  explicit SeededDefaultGenerator(uint64_t seed) : generator_(at::detail::getDefaultCPUGenerator()) {
    std::lock_guard<std::mutex> lock(generator_.mutex());
    saved_ = generator_.get_state();
    generator_.set_current_seed(seed);
  }
  ~SeededDefaultGenerator() {
    std::lock_guard<std::mutex> lock(generator_.mutex());
    generator_.set_state(saved_);
  }
  SeededDefaultGenerator(const SeededDefaultGenerator&) = delete;
  SeededDefaultGenerator& operator=(const SeededDefaultGenerator&) = delete;

 private:
  at::Generator generator_;
  at::Tensor saved_;
};

}  // namespace fibertune
