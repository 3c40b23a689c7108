// Data parallelism on torch's c10d: one process per device, gradients averaged with an
// all-reduce after each micro-batch accumulation, Gloo on CPU, NCCL on CUDA. Processes find
// each other the way torchrun sets them up, so the same launch scripts work for one machine and
// for several: RANK, WORLD_SIZE, LOCAL_RANK, MASTER_ADDR, MASTER_PORT.
//
// Every rank holds the same parameters (broadcast from rank 0 at start) and the same optimiser
// state; the loader gives rank r the r-th share of each global batch (data/loader.h), so the
// averaged gradient equals the single-process gradient of the whole global batch (exactly in
// real arithmetic; to rounding in floating point).
#pragma once

#include <torch/torch.h>

#include <chrono>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace fibertune {

// TOML keys `distributed.*`.
struct DistributedOptions {
  // distributed.backend: "auto" (NCCL for CUDA devices, else Gloo), "gloo" or "nccl".
  std::string backend = "auto";
  // distributed.timeout_s: how long a collective (and the rendezvous) may wait.
  int64_t timeout_s = 600;
};

// Where this process sits, from the environment. Without WORLD_SIZE (or with 1) the run is a
// single process. Throws fibertune::Error naming the variable that is missing or malformed.
struct ProcessPlacement {
  int64_t rank = 0;
  int64_t world_size = 1;
  int64_t local_rank = 0;
  std::string master_addr = "127.0.0.1";
  int64_t master_port = 29500;
};
// LOCAL_RANK defaults to RANK (one node), MASTER_ADDR to 127.0.0.1, MASTER_PORT to 29500.
ProcessPlacement placement_from_environment();

// Whether collective backend `backend` ("gloo" or "nccl") is compiled into this build: Gloo
// needs the Gloo headers at build time (Debian: libgloo-dev), NCCL a CUDA LibTorch built with
// it. A world of one process needs neither.
bool distributed_backend_available(const std::string& backend);

class ProcessGroup {
 public:
  // Joins the group `placement` describes (a TCPStore rendezvous at master_addr:master_port,
  // rank 0 hosting it). For world_size 1 no store or backend is created and every collective is
  // the identity. `device` picks the backend under "auto". Throws fibertune::Error when the
  // backend is not in this LibTorch build (naming it) or the rendezvous times out.
  ProcessGroup(const ProcessPlacement& placement, const DistributedOptions& options, const torch::Device& device);
  ~ProcessGroup();
  ProcessGroup(const ProcessGroup&) = delete;
  ProcessGroup& operator=(const ProcessGroup&) = delete;

  int64_t rank() const { return placement_.rank; }
  int64_t world_size() const { return placement_.world_size; }
  bool is_main() const { return placement_.rank == 0; }

  // Copies rank 0's values into every rank's tensors, in place (bitwise, any dense dtype, in
  // flattened buckets). Every rank passes tensors of the same shapes and dtypes.
  void broadcast(std::vector<torch::Tensor>& tensors);
  // Replaces each defined gradient of `parameters` by its mean over the ranks, in flattened
  // buckets of at most bucket_bytes (one all-reduce per bucket, per device and dtype; a larger
  // tensor is a bucket of its own and is reduced in place). Gloo sums float16/bfloat16 buckets
  // in float32. Every rank must pass the same parameters with the same defined gradients: one
  // small all-reduce of a fingerprint (which gradients exist, their sizes and dtypes) checks
  // that first, and a mismatch throws fibertune::Error on every rank. Undefined gradients stay
  // undefined.
  void average_gradients(const std::vector<torch::Tensor>& parameters, int64_t bucket_bytes = 25 << 20);
  // The mean over ranks of per-rank scalars (metrics), in one float64 all-reduce.
  std::vector<double> mean(const std::vector<double>& values);
  // Replaces each tensor by its sum over the ranks, in place, in one all-reduce of their
  // concatenation (all of one dtype and device; the online probe's float64 batch statistics).
  void sum(std::vector<torch::Tensor>& tensors);
  // Returns once every rank has called it.
  void barrier();
  // Collectives throw fibertune::Error naming the operation and the group's address when a peer
  // fails or distributed.timeout_s passes.

 private:
  struct Impl;
  ProcessPlacement placement_;
  std::unique_ptr<Impl> impl_;
};

}  // namespace fibertune
