// Devices by name, synchronised timing and peak memory: what every command that computes
// (train, eval, serve, diagnose and the bench subcommands) shares for `--device`.
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <optional>
#include <string>

namespace fibertune {

// "cpu", "cuda" (the GPU of `local_rank`, 0 outside data parallel runs) or "cuda:N". Throws
// "WHAT: ..." naming the device for a malformed name, a build or machine without CUDA, or a GPU
// index past the device count.
torch::Device parse_device(const std::string& name, const std::string& what, int64_t local_rank = 0);

// Waits until every kernel queued on `device` has finished (CUDA); returns at once on the CPU.
// Timings of device work call it before reading the clock.
void synchronize(const torch::Device& device);

// Peak memory since the last reset_peak_memory(device): on CUDA the caching allocator's peak of
// allocated bytes; on the CPU the process's peak resident set (VmHWM, reset through
// /proc/self/clear_refs). Empty where this build or system cannot tell (memory_source says why).
void reset_peak_memory(const torch::Device& device);
std::optional<uint64_t> peak_memory_bytes(const torch::Device& device);
// "cuda caching allocator (allocated)", "process peak RSS", or why peak memory is unavailable.
std::string memory_source(const torch::Device& device);

}  // namespace fibertune
