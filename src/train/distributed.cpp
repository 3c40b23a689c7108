// Data parallelism on c10d (see distributed.h). The backends are compiled in only when this
// LibTorch build has them: Gloo when its headers were found (FIBERTUNE_HAVE_GLOO, which also
// defines USE_C10D_GLOO for the c10d header), NCCL when CMake detected a CUDA LibTorch with
// ProcessGroupNCCL (FIBERTUNE_HAVE_NCCL, with USE_C10D_NCCL). A world of one process needs
// neither.
#include "train/distributed.h"

#include "core/error.h"

#include <torch/csrc/distributed/c10d/PrefixStore.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>
#if defined(FIBERTUNE_HAVE_GLOO)
#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#endif
#if defined(FIBERTUNE_HAVE_NCCL)
#include <torch/csrc/distributed/c10d/ProcessGroupNCCL.hpp>
#endif

#include <algorithm>
#include <cerrno>
#include <cstdlib>
#include <exception>
#include <limits>
#include <map>
#include <tuple>

namespace fibertune {

namespace {

// The one version-specific type: LibTorch 2.0 split c10d's ProcessGroup into a dispatching
// front and per-device Backends; ProcessGroupGloo/NCCL derive from Backend since then and from
// ProcessGroup before. broadcast/allreduce and Work::wait have the same signatures in both.
#if TORCH_VERSION_MAJOR >= 2
using C10dBackend = c10d::Backend;
#else
using C10dBackend = c10d::ProcessGroup;
#endif

// c10::Error::what() carries a C++ backtrace; one line is what our messages want.
std::string describe(const std::exception& e) {
  if (const auto* c10_error = dynamic_cast<const c10::Error*>(&e)) {
    std::string message = c10_error->what_without_backtrace();
    std::replace(message.begin(), message.end(), '\n', ' ');
    return message;
  }
  return e.what();
}

// The value of environment variable `name` as an integer in [low, high], or `fallback` when unset.
int64_t env_int(const char* name, int64_t fallback, int64_t low, int64_t high) {
  const char* text = std::getenv(name);
  if (text == nullptr) return fallback;
  errno = 0;
  char* end = nullptr;
  const long long value = std::strtoll(text, &end, 10);
  check(*text != '\0' && *end == '\0' && errno == 0, "environment variable ", name, "='", text, "' is not an integer");
  check(value >= low && value <= high, "environment variable ", name, "=", value, " is out of range: expected ", low,
        "..", high);
  return value;
}

std::string resolve_backend(const DistributedOptions& options, const torch::Device& device) {
  const std::string& name = options.backend;
  check(name == "auto" || name == "gloo" || name == "nccl", "distributed.backend='", name,
        "' is not one of auto, gloo, nccl");
  if (name != "auto") return name;
  return device.is_cuda() ? "nccl" : "gloo";
}

// Gloo has no reduction kernels for the 16-bit float types in every LibTorch build: their
// buckets are summed in float32 (also the more accurate sum) and rounded back on copy-out.
torch::ScalarType reduce_dtype(torch::ScalarType dtype, const std::string& backend) {
  if (backend == "gloo" && (dtype == torch::kHalf || dtype == torch::kBFloat16)) return torch::kFloat;
  return dtype;
}

// Broadcast only moves bytes, so any dtype can travel as a type of its width that every backend
// knows (Gloo has no int16 or, before LibTorch 2.x, bfloat16; half is bitwise-copied like any).
torch::Tensor as_transport(const torch::Tensor& flat) {
  switch (flat.element_size()) {
    case 1: return flat.view(torch::kUInt8);
    case 2: return flat.view(torch::kHalf);
    case 4: return flat.view(torch::kInt);
    case 8: return flat.view(torch::kLong);
    default: return flat;
  }
}

// One flat buffer and the tensors it carries (`tensors[i]` occupies [offsets[i], offsets[i] +
// numel) of it).
struct Bucket {
  std::vector<torch::Tensor> tensors;
  std::vector<int64_t> offsets;
  int64_t numel = 0;
  torch::ScalarType dtype = torch::kFloat;  // the tensors' dtype
  torch::Device device = torch::kCPU;
};

// Groups `tensors` by (device, dtype) in their given order and cuts each group into buckets of at
// most `bucket_bytes` (a tensor larger than that gets a bucket of its own).
std::vector<Bucket> make_buckets(const std::vector<torch::Tensor>& tensors, int64_t bucket_bytes) {
  std::vector<Bucket> done;
  // Open bucket per (device type, device index, dtype); a std::map keeps the order deterministic,
  // which every rank relies on to issue the same collectives in the same order.
  std::map<std::tuple<int, int, int>, Bucket> open;
  for (const auto& t : tensors) {
    const auto key = std::make_tuple(static_cast<int>(t.device().type()), static_cast<int>(t.device().index()),
                                     static_cast<int>(t.scalar_type()));
    auto it = open.find(key);
    const int64_t bytes = t.numel() * static_cast<int64_t>(t.element_size());
    if (it != open.end() && it->second.numel > 0 &&
        (it->second.numel * static_cast<int64_t>(t.element_size()) + bytes > bucket_bytes)) {
      done.push_back(std::move(it->second));
      open.erase(it);
      it = open.end();
    }
    if (it == open.end()) {
      Bucket fresh;
      fresh.dtype = t.scalar_type();
      fresh.device = t.device();
      it = open.emplace(key, std::move(fresh)).first;
    }
    it->second.tensors.push_back(t);
    it->second.offsets.push_back(it->second.numel);
    it->second.numel += t.numel();
  }
  for (auto& [key, bucket] : open) done.push_back(std::move(bucket));
  return done;
}

// Copies the bucket's tensors into `flat` ([numel], any dtype they convert to).
void pack(const Bucket& bucket, torch::Tensor& flat) {
  for (size_t i = 0; i < bucket.tensors.size(); ++i) {
    const auto& t = bucket.tensors[i];
    flat.narrow(0, bucket.offsets[i], t.numel()).view(t.sizes()).copy_(t);
  }
}

// Copies `flat` back into the bucket's tensors (converting to their dtype).
void unpack(const Bucket& bucket, const torch::Tensor& flat) {
  for (size_t i = 0; i < bucket.tensors.size(); ++i) {
    auto t = bucket.tensors[i];
    t.copy_(flat.narrow(0, bucket.offsets[i], t.numel()).view(t.sizes()));
  }
}

// A bucket that is one contiguous tensor already in the reduction dtype needs no flat copy.
bool reduce_in_place(const Bucket& bucket, torch::ScalarType dtype) {
  return bucket.tensors.size() == 1 && bucket.tensors[0].is_contiguous() && bucket.dtype == dtype;
}

}  // namespace

ProcessPlacement placement_from_environment() {
  ProcessPlacement placement;
  placement.world_size = env_int("WORLD_SIZE", 1, 1, std::numeric_limits<int32_t>::max());
  if (placement.world_size > 1) {
    check(std::getenv("RANK") != nullptr, "environment variable RANK is not set but WORLD_SIZE=", placement.world_size,
          " is (start the workers with `fibertune train --nproc-per-node N` or torchrun)");
  }
  placement.rank = env_int("RANK", 0, 0, placement.world_size - 1);
  // Without LOCAL_RANK the processes are taken to share one node.
  placement.local_rank = env_int("LOCAL_RANK", placement.rank, 0, placement.world_size - 1);
  if (const char* addr = std::getenv("MASTER_ADDR")) {
    check(*addr != '\0', "environment variable MASTER_ADDR is empty: expected a host name or address");
    placement.master_addr = addr;
  }
  placement.master_port = env_int("MASTER_PORT", placement.master_port, 1, 65535);
  return placement;
}

bool distributed_backend_available(const std::string& backend) {
#if defined(FIBERTUNE_HAVE_GLOO)
  if (backend == "gloo") return true;
#endif
#if defined(FIBERTUNE_HAVE_NCCL)
  if (backend == "nccl") return true;
#endif
  return false;
}

struct ProcessGroup::Impl {
  std::string backend_name;
  std::string where;  // "addr:port" for messages
  std::chrono::milliseconds timeout{0};
  torch::Device device = torch::kCPU;  // where mean() and barrier() put their tensors
  c10::intrusive_ptr<c10d::Store> store;
  c10::intrusive_ptr<C10dBackend> backend;
  // Flat buffers reused across average_gradients calls, one per bucket position.
  std::vector<torch::Tensor> buffers;

  // The collective's failure (a peer died, the timeout passed) as one line naming the group.
  [[noreturn]] void collective_failed(const char* what, const std::exception& e) const {
    fail("distributed: ", what, " over ", backend_name, " (group at ", where, ") failed: ", describe(e));
  }

  void wait(const c10::intrusive_ptr<c10d::Work>& work, const char* what) const {
    try {
      work->wait(timeout);
    } catch (const std::exception& e) {
      collective_failed(what, e);
    }
  }

  c10::intrusive_ptr<c10d::Work> allreduce(torch::Tensor& tensor, c10d::ReduceOp op, const char* what) {
    std::vector<torch::Tensor> tensors{tensor};
    c10d::AllreduceOptions opts;
    opts.reduceOp = op;
    opts.timeout = timeout;
    try {
      return backend->allreduce(tensors, opts);
    } catch (const std::exception& e) {
      collective_failed(what, e);
    }
  }

  c10::intrusive_ptr<c10d::Work> broadcast(torch::Tensor& tensor, const char* what) {
    std::vector<torch::Tensor> tensors{tensor};
    c10d::BroadcastOptions opts;
    opts.rootRank = 0;
    opts.timeout = timeout;
    try {
      return backend->broadcast(tensors, opts);
    } catch (const std::exception& e) {
      collective_failed(what, e);
    }
  }

  torch::Tensor& buffer(size_t index, int64_t numel, torch::ScalarType dtype, const torch::Device& on) {
    if (buffers.size() <= index) buffers.resize(index + 1);
    auto& b = buffers[index];
    if (!b.defined() || b.numel() != numel || b.scalar_type() != dtype || b.device() != on) {
      b = torch::empty({numel}, torch::TensorOptions().dtype(dtype).device(on));
    }
    return b;
  }
};

ProcessGroup::ProcessGroup(const ProcessPlacement& placement, const DistributedOptions& options,
                           const torch::Device& device)
    : placement_(placement), impl_(std::make_unique<Impl>()) {
  check(placement.world_size >= 1, "distributed: world_size=", placement.world_size, " must be at least 1");
  check(placement.rank >= 0 && placement.rank < placement.world_size, "distributed: rank=", placement.rank,
        " is outside 0..", placement.world_size - 1);
  check(options.timeout_s > 0, "distributed.timeout_s=", options.timeout_s, " must be positive");
  check(placement.master_port >= 1 && placement.master_port <= 65535,
        "distributed: master_port=", placement.master_port, " is outside 1..65535");
  impl_->backend_name = resolve_backend(options, device);
  impl_->where = placement.master_addr + ":" + std::to_string(placement.master_port);
  impl_->timeout = std::chrono::milliseconds(options.timeout_s * 1000);
  impl_->device = device;
  if (placement.world_size == 1) return;  // every collective is the identity

  check(
      distributed_backend_available(impl_->backend_name), "distributed.backend='", impl_->backend_name,
      "' is not available in this build (",
      impl_->backend_name == "nccl" ? "needs a CUDA LibTorch with NCCL" : "needs the Gloo headers, Debian: libgloo-dev",
      "); world_size ", placement.world_size, " needs it");
  if (impl_->backend_name == "nccl")
    check(device.is_cuda(), "distributed.backend='nccl' needs a CUDA device, got ", device.str());

  // Rendezvous: rank 0 hosts the store and waits for the others to connect; the others retry
  // until the timeout.
  c10d::TCPStoreOptions store_options;
  store_options.port = static_cast<uint16_t>(placement.master_port);
  store_options.isServer = placement.rank == 0;
  store_options.numWorkers = static_cast<size_t>(placement.world_size);
  store_options.waitWorkers = true;
  store_options.timeout = impl_->timeout;
  try {
    auto tcp = c10::make_intrusive<c10d::TCPStore>(placement.master_addr, store_options);
    // The prefix keeps our keys apart from anything else sharing the store.
    impl_->store = c10::make_intrusive<c10d::PrefixStore>("fibertune/", tcp);
  } catch (const std::exception& e) {
    fail("distributed: rendezvous at ", impl_->where, " (rank ", placement.rank, " of ", placement.world_size, ", ",
         placement.rank == 0 ? "hosting" : "connecting", ", timeout ", options.timeout_s, " s) failed: ", describe(e));
  }

  try {
#if defined(FIBERTUNE_HAVE_GLOO)
    if (impl_->backend_name == "gloo") {
      auto gloo_options = c10d::ProcessGroupGloo::Options::create(impl_->timeout);
      // GLOO_SOCKET_IFNAME picks the network interface as it does for torch.distributed; a
      // loopback master means a single-node run, which needs no name resolution at all.
      if (const char* ifname = std::getenv("GLOO_SOCKET_IFNAME")) {
        gloo_options->devices.push_back(c10d::ProcessGroupGloo::createDeviceForInterface(ifname));
      } else if (placement.master_addr == "localhost" || placement.master_addr.starts_with("127.")) {
        gloo_options->devices.push_back(c10d::ProcessGroupGloo::createDeviceForHostname("127.0.0.1"));
      } else {
        gloo_options->devices.push_back(c10d::ProcessGroupGloo::createDefaultDevice());
      }
      gloo_options->threads = 2;
      impl_->backend = c10::make_intrusive<c10d::ProcessGroupGloo>(
          impl_->store, static_cast<int>(placement.rank), static_cast<int>(placement.world_size), gloo_options);
    }
#endif
#if defined(FIBERTUNE_HAVE_NCCL)
    if (impl_->backend_name == "nccl") {
      auto nccl_options = c10d::ProcessGroupNCCL::Options::create();
      nccl_options->timeout = impl_->timeout;
      impl_->backend = c10::make_intrusive<c10d::ProcessGroupNCCL>(
          impl_->store, static_cast<int>(placement.rank), static_cast<int>(placement.world_size), nccl_options);
    }
#endif
  } catch (const std::exception& e) {
    fail("distributed: joining the ", impl_->backend_name, " group at ", impl_->where, " (rank ", placement.rank,
         " of ", placement.world_size, ") failed: ", describe(e));
  }
  check(impl_->backend.defined(), "distributed: no backend for '", impl_->backend_name, "'");
}

ProcessGroup::~ProcessGroup() = default;

void ProcessGroup::broadcast(std::vector<torch::Tensor>& tensors) {
  if (world_size() == 1 || tensors.empty()) return;
  torch::NoGradGuard no_grad;  // parameters are leaves that require grad
  for (size_t i = 0; i < tensors.size(); ++i) {
    check(tensors[i].defined(), "distributed: broadcast tensor ", i, " is undefined");
    check(!tensors[i].is_sparse(), "distributed: broadcast tensor ", i, " is sparse; only dense tensors are supported");
  }
  const auto buckets = make_buckets(tensors, 25 << 20);
  std::vector<torch::Tensor> flats(buckets.size());
  std::vector<c10::intrusive_ptr<c10d::Work>> works(buckets.size());
  for (size_t b = 0; b < buckets.size(); ++b) {
    const auto& bucket = buckets[b];
    if (reduce_in_place(bucket, bucket.dtype)) {
      flats[b] = bucket.tensors[0].view({-1});
    } else {
      flats[b] = torch::empty({bucket.numel}, torch::TensorOptions().dtype(bucket.dtype).device(bucket.device));
      pack(bucket, flats[b]);
    }
    auto transport = as_transport(flats[b]);
    works[b] = impl_->broadcast(transport, "broadcast");
  }
  for (size_t b = 0; b < buckets.size(); ++b) {
    impl_->wait(works[b], "broadcast");
    if (!reduce_in_place(buckets[b], buckets[b].dtype)) unpack(buckets[b], flats[b]);
  }
}

void ProcessGroup::average_gradients(const std::vector<torch::Tensor>& parameters, int64_t bucket_bytes) {
  if (world_size() == 1) return;
  check(bucket_bytes > 0, "distributed: bucket_bytes=", bucket_bytes, " must be positive");
  torch::NoGradGuard no_grad;
  std::vector<torch::Tensor> grads;
  grads.reserve(parameters.size());
  // A fingerprint of which gradients exist and their shapes and dtypes: ranks that disagree would
  // otherwise sum unrelated numbers (or hang), so they are compared first in one small all-reduce.
  uint64_t fingerprint = 1469598103934665603ull;
  const auto mix = [&fingerprint](uint64_t v) { fingerprint = (fingerprint ^ v) * 1099511628211ull; };
  for (size_t i = 0; i < parameters.size(); ++i) {
    const auto& p = parameters[i];
    check(p.defined(), "distributed: parameter ", i, " is undefined");
    const auto& g = p.grad();
    if (!g.defined()) {
      mix(0xffffffffull);
      continue;
    }
    check(!g.is_sparse(), "distributed: the gradient of parameter ", i,
          " is sparse; only dense gradients are supported");
    mix(static_cast<uint64_t>(g.numel()));
    mix(static_cast<uint64_t>(g.scalar_type()));
    grads.push_back(g);
  }
  auto check_tensor = torch::tensor({static_cast<int64_t>(fingerprint >> 2), -static_cast<int64_t>(fingerprint >> 2)},
                                    torch::TensorOptions().dtype(torch::kLong).device(impl_->device));
  impl_->wait(impl_->allreduce(check_tensor, c10d::ReduceOp::MAX, "gradient check"), "gradient check");
  const auto agreed = check_tensor.cpu();
  check(agreed[0].item<int64_t>() == -agreed[1].item<int64_t>(), "distributed: the ranks' gradients differ (rank ",
        rank(), " has ", grads.size(), " defined gradients of ", parameters.size(),
        " parameters): every rank must pass the same parameters with the same defined gradients");
  if (grads.empty()) return;

  const auto buckets = make_buckets(grads, bucket_bytes);
  const double scale = 1.0 / static_cast<double>(world_size());
  std::vector<torch::Tensor> flats(buckets.size());
  std::vector<c10::intrusive_ptr<c10d::Work>> works(buckets.size());
  // Pack bucket b+1 while bucket b is being reduced (the backends run collectives on their own
  // threads / streams).
  for (size_t b = 0; b < buckets.size(); ++b) {
    const auto& bucket = buckets[b];
    const auto dtype = reduce_dtype(bucket.dtype, impl_->backend_name);
    if (reduce_in_place(bucket, dtype)) {
      flats[b] = bucket.tensors[0].view({-1});
    } else {
      flats[b] = impl_->buffer(b, bucket.numel, dtype, bucket.device);
      pack(bucket, flats[b]);
    }
    works[b] = impl_->allreduce(flats[b], c10d::ReduceOp::SUM, "gradient all-reduce");
  }
  for (size_t b = 0; b < buckets.size(); ++b) {
    impl_->wait(works[b], "gradient all-reduce");
    flats[b].mul_(scale);
    if (!reduce_in_place(buckets[b], flats[b].scalar_type())) unpack(buckets[b], flats[b]);
  }
}

std::vector<double> ProcessGroup::mean(const std::vector<double>& values) {
  if (world_size() == 1 || values.empty()) return values;
  auto t = torch::tensor(values, torch::TensorOptions().dtype(torch::kDouble)).to(impl_->device);
  impl_->wait(impl_->allreduce(t, c10d::ReduceOp::SUM, "mean"), "mean");
  t = t.cpu() / static_cast<double>(world_size());
  return {t.data_ptr<double>(), t.data_ptr<double>() + t.numel()};
}

void ProcessGroup::sum(std::vector<torch::Tensor>& tensors) {
  if (world_size() == 1 || tensors.empty()) return;
  std::vector<torch::Tensor> flat;
  for (const auto& t : tensors) {
    check(t.scalar_type() == tensors[0].scalar_type() && t.device() == tensors[0].device(),
          "sum: every tensor must have one dtype and device");
    flat.push_back(t.reshape({-1}));
  }
  auto buffer = torch::cat(flat);
  impl_->wait(impl_->allreduce(buffer, c10d::ReduceOp::SUM, "sum"), "sum");
  int64_t at = 0;
  for (auto& t : tensors) {
    t.copy_(buffer.narrow(0, at, t.numel()).view(t.sizes()));
    at += t.numel();
  }
}

void ProcessGroup::barrier() {
  if (world_size() == 1) return;
  // A one-element all-reduce: nobody returns before everybody contributed. Unlike NCCL's
  // barrier it needs no guess of which GPU this rank uses.
  auto t = torch::zeros({1}, torch::TensorOptions().dtype(torch::kFloat).device(impl_->device));
  impl_->wait(impl_->allreduce(t, c10d::ReduceOp::SUM, "barrier"), "barrier");
  if (t.is_cuda()) (void)t.cpu();  // the all-reduce is only queued on the stream until then
}

}  // namespace fibertune
