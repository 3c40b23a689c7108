// Data parallelism (train/distributed.h) and the local launcher (train/launch.h).
//
// The multi-process cases fork one child per rank; each child joins a Gloo group on a free
// localhost port, runs the case and sends its numbers back through a pipe, and the parent
// asserts on them. launch_workers runs the test-only program distributed_test_worker.
#include "train/distributed.h"
#include "train/launch.h"

#include "core/error.h"
#include "objective/action_probe.h"
#include "objective/objective.h"
#include "objective/ridge_filter.h"
#include "support/test_support.h"

#include <ATen/CPUGeneratorImpl.h>
#include <arpa/inet.h>
#include <fcntl.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <poll.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <optional>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

namespace fibertune {
namespace {

using testing::error_of;

using ::testing::HasSubstr;

int free_port() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  socklen_t len = sizeof(addr);
  ::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr));
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len);
  ::close(fd);
  return ntohs(addr.sin_port);
}

// Sets (or with nullopt unsets) environment variables for one scope, restoring them after.
class ScopedEnv {
 public:
  ScopedEnv(std::initializer_list<std::pair<const char*, std::optional<std::string>>> vars) {
    for (const auto& [name, value] : vars) {
      const char* old = std::getenv(name);
      saved_.emplace_back(name, old ? std::optional<std::string>(old) : std::nullopt);
      if (value)
        ::setenv(name, value->c_str(), 1);
      else
        ::unsetenv(name);
    }
  }
  ~ScopedEnv() {
    for (const auto& [name, value] : saved_) {
      if (value)
        ::setenv(name.c_str(), value->c_str(), 1);
      else
        ::unsetenv(name.c_str());
    }
  }

 private:
  std::vector<std::pair<std::string, std::optional<std::string>>> saved_;
};

// ---------------------------------------------------------------- one process, environment

TEST(Distributed, WorldSizeOneIsTheIdentity) {
  ProcessGroup group(ProcessPlacement{}, DistributedOptions{}, torch::kCPU);
  EXPECT_EQ(group.rank(), 0);
  EXPECT_EQ(group.world_size(), 1);
  EXPECT_TRUE(group.is_main());

  auto w = torch::arange(6, torch::kFloat).reshape({2, 3}).requires_grad_();
  w.mutable_grad() = torch::full({2, 3}, 2.5);
  std::vector<torch::Tensor> tensors{w};
  group.broadcast(tensors);
  group.average_gradients({w}, 8);
  group.barrier();
  EXPECT_TRUE(torch::equal(w.detach(), torch::arange(6, torch::kFloat).reshape({2, 3})));
  EXPECT_TRUE(torch::equal(w.grad(), torch::full({2, 3}, 2.5)));
  EXPECT_EQ(group.mean({1.5, -2.0}), (std::vector<double>{1.5, -2.0}));
  // Without a second process no backend is needed, whatever the build has.
  DistributedOptions nccl;
  nccl.backend = "nccl";
  EXPECT_NO_THROW(ProcessGroup(ProcessPlacement{}, nccl, torch::kCPU));
}

TEST(Distributed, OptionsAreValidated) {
  DistributedOptions bad_backend;
  bad_backend.backend = "mpi";
  EXPECT_THAT(error_of([&] { ProcessGroup(ProcessPlacement{}, bad_backend, torch::kCPU); }),
              HasSubstr("distributed.backend='mpi' is not one of auto, gloo, nccl"));
  DistributedOptions bad_timeout;
  bad_timeout.timeout_s = 0;
  EXPECT_THAT(error_of([&] { ProcessGroup(ProcessPlacement{}, bad_timeout, torch::kCPU); }),
              HasSubstr("distributed.timeout_s=0"));
  ProcessPlacement outside;
  outside.world_size = 2;
  outside.rank = 2;
  EXPECT_THAT(error_of([&] { ProcessGroup(outside, DistributedOptions{}, torch::kCPU); }),
              HasSubstr("rank=2 is outside 0..1"));
  if (!distributed_backend_available("nccl")) {
    ProcessPlacement two;
    two.world_size = 2;
    DistributedOptions nccl;
    nccl.backend = "nccl";
    EXPECT_THAT(error_of([&] { ProcessGroup(two, nccl, torch::kCPU); }),
                HasSubstr("distributed.backend='nccl' is not available in this build"));
  }
}

TEST(Distributed, PlacementFromEnvironment) {
  {
    ScopedEnv env({{"RANK", std::nullopt},
                   {"WORLD_SIZE", std::nullopt},
                   {"LOCAL_RANK", std::nullopt},
                   {"MASTER_ADDR", std::nullopt},
                   {"MASTER_PORT", std::nullopt}});
    const auto p = placement_from_environment();
    EXPECT_EQ(p.rank, 0);
    EXPECT_EQ(p.world_size, 1);
    EXPECT_EQ(p.local_rank, 0);
    EXPECT_EQ(p.master_addr, "127.0.0.1");
    EXPECT_EQ(p.master_port, 29500);
  }
  {
    ScopedEnv env(
        {{"RANK", "5"}, {"WORLD_SIZE", "8"}, {"LOCAL_RANK", "1"}, {"MASTER_ADDR", "node0"}, {"MASTER_PORT", "1234"}});
    const auto p = placement_from_environment();
    EXPECT_EQ(p.rank, 5);
    EXPECT_EQ(p.world_size, 8);
    EXPECT_EQ(p.local_rank, 1);
    EXPECT_EQ(p.master_addr, "node0");
    EXPECT_EQ(p.master_port, 1234);
  }
  {
    ScopedEnv env({{"RANK", "3"}, {"WORLD_SIZE", "4"}, {"LOCAL_RANK", std::nullopt}});
    EXPECT_EQ(placement_from_environment().local_rank, 3);  // one node: local = global
  }
  const auto env_error = [](std::initializer_list<std::pair<const char*, std::optional<std::string>>> vars) {
    ScopedEnv env(vars);
    return error_of([] { placement_from_environment(); });
  };
  EXPECT_THAT(env_error({{"RANK", std::nullopt}, {"WORLD_SIZE", "2"}}),
              HasSubstr("environment variable RANK is not set"));
  EXPECT_THAT(env_error({{"RANK", "x1"}, {"WORLD_SIZE", "2"}}),
              HasSubstr("environment variable RANK='x1' is not an integer"));
  EXPECT_THAT(env_error({{"RANK", "2"}, {"WORLD_SIZE", "2"}}),
              HasSubstr("environment variable RANK=2 is out of range: expected 0..1"));
  EXPECT_THAT(env_error({{"RANK", "0"}, {"WORLD_SIZE", "0"}}), HasSubstr("environment variable WORLD_SIZE=0"));
  EXPECT_THAT(env_error({{"RANK", "0"}, {"WORLD_SIZE", "2"}, {"MASTER_PORT", "70000"}}),
              HasSubstr("environment variable MASTER_PORT=70000 is out of range"));
  EXPECT_THAT(env_error({{"RANK", "0"}, {"WORLD_SIZE", "2"}, {"MASTER_ADDR", ""}}),
              HasSubstr("environment variable MASTER_ADDR is empty"));
  EXPECT_THAT(env_error({{"RANK", "0"}, {"WORLD_SIZE", "2"}, {"LOCAL_RANK", "-1"}}),
              HasSubstr("environment variable LOCAL_RANK=-1 is out of range"));
}

// ---------------------------------------------------------------- two processes over Gloo

struct RankResult {
  int exit_code = -1;
  std::vector<double> values;
  std::string error;  // the child's exception, if any
};

using RankFn = std::function<std::vector<double>(ProcessGroup&)>;

// Runs `fn` on `world` forked ranks of one Gloo group on localhost and returns what each
// rank returned (or threw).
std::vector<RankResult> run_ranks(int world, const RankFn& fn) {
  const int port = free_port();
  std::vector<pid_t> pids;
  std::vector<int> pipes;
  for (int rank = 0; rank < world; ++rank) {
    int fds[2];
    if (::pipe(fds) != 0) ADD_FAILURE() << "pipe: " << std::strerror(errno);
    const pid_t pid = ::fork();
    if (pid == 0) {
      ::close(fds[0]);
      torch::set_num_threads(1);  // the parent's thread pool does not survive fork
      // A client that finds no store yet retries only after c10d's 1 s back-off; give rank 0
      // a moment to start hosting it.
      if (rank > 0) std::this_thread::sleep_for(std::chrono::milliseconds(100));
      std::string payload;
      int code = 0;
      try {
        DistributedOptions options;
        options.backend = "gloo";
        options.timeout_s = 30;
        ProcessPlacement placement{rank, world, rank, "127.0.0.1", port};
        ProcessGroup group(placement, options, torch::kCPU);
        const auto values = fn(group);
        payload = "V" + std::string(reinterpret_cast<const char*>(values.data()), values.size() * sizeof(double));
      } catch (const std::exception& e) {
        payload = std::string("E") + e.what();
        code = 1;
      }
      size_t done = 0;
      while (done < payload.size()) {
        const ssize_t n = ::write(fds[1], payload.data() + done, payload.size() - done);
        if (n <= 0) break;
        done += static_cast<size_t>(n);
      }
      ::_exit(code);
    }
    ::close(fds[1]);
    pids.push_back(pid);
    pipes.push_back(fds[0]);
  }
  std::vector<RankResult> results(static_cast<size_t>(world));
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(90);
  for (int rank = 0; rank < world; ++rank) {
    std::string payload;
    char chunk[4096];
    for (;;) {
      pollfd p{pipes[rank], POLLIN, 0};
      const auto left =
          std::chrono::duration_cast<std::chrono::milliseconds>(deadline - std::chrono::steady_clock::now());
      if (left.count() <= 0 || ::poll(&p, 1, static_cast<int>(left.count())) <= 0) {
        for (pid_t pid : pids) ::kill(pid, SIGKILL);
        ADD_FAILURE() << "rank " << rank << " did not finish in 90 s";
        break;
      }
      const ssize_t n = ::read(pipes[rank], chunk, sizeof(chunk));
      if (n <= 0) break;
      payload.append(chunk, static_cast<size_t>(n));
    }
    ::close(pipes[rank]);
    auto& r = results[rank];
    if (!payload.empty() && payload[0] == 'V') {
      r.values.resize((payload.size() - 1) / sizeof(double));
      std::memcpy(r.values.data(), payload.data() + 1, r.values.size() * sizeof(double));
    } else if (!payload.empty()) {
      r.error = payload.substr(1);
    }
  }
  for (int rank = 0; rank < world; ++rank) {
    int status = 0;
    ::waitpid(pids[rank], &status, 0);
    results[rank].exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  }
  return results;
}

std::vector<double> to_values(const std::vector<torch::Tensor>& tensors) {
  std::vector<double> out;
  for (const auto& t : tensors) {
    const auto d = t.detach().to(torch::kDouble).contiguous().reshape({-1});
    out.insert(out.end(), d.data_ptr<double>(), d.data_ptr<double>() + d.numel());
  }
  return out;
}

#define SKIP_WITHOUT_GLOO()                   \
  if (!distributed_backend_available("gloo")) \
  GTEST_SKIP() << "this build has no c10d Gloo backend (Debian: libgloo-dev at build time)"

void expect_ranks_ok(const std::vector<RankResult>& results) {
  for (size_t r = 0; r < results.size(); ++r) {
    EXPECT_EQ(results[r].exit_code, 0) << "rank " << r << ": " << results[r].error;
  }
}

void expect_near(const std::vector<double>& got, const std::vector<double>& want, double tol, const std::string& what) {
  ASSERT_EQ(got.size(), want.size()) << what;
  for (size_t i = 0; i < got.size(); ++i) EXPECT_NEAR(got[i], want[i], tol) << what << " element " << i;
}

// Tensors of several dtypes, one non-contiguous and one parameter, filled from `rank`.
std::vector<torch::Tensor> broadcast_tensors(int64_t rank) {
  const double r = static_cast<double>(rank);
  return {
      (torch::arange(12, torch::kFloat) + 10 * r).reshape({3, 4}),
      torch::arange(5, torch::kDouble) * (r + 1) - 0.5,
      torch::tensor({int64_t{7} + rank, int64_t{-3} * rank}),
      (torch::arange(3, torch::kFloat) * 0.5 + r).to(torch::kBFloat16),
      torch::tensor({rank == 0, rank != 0, true, false}),
      (torch::arange(6, torch::kFloat) - r).reshape({2, 3}).t(),  // non-contiguous view
      (torch::ones({4}) * (r + 3)).requires_grad_(),
  };
}

TEST(DistributedGloo, BroadcastCopiesRankZero) {
  SKIP_WITHOUT_GLOO();
  const auto results = run_ranks(2, [](ProcessGroup& group) {
    auto tensors = broadcast_tensors(group.rank());
    group.broadcast(tensors);
    return to_values(tensors);
  });
  expect_ranks_ok(results);
  const auto want = to_values(broadcast_tensors(0));
  for (const auto& r : results) expect_near(r.values, want, 0.0, "broadcast");
}

TEST(DistributedGloo, MeanAndBarrier) {
  SKIP_WITHOUT_GLOO();
  const auto results = run_ranks(2, [](ProcessGroup& group) {
    const double r = static_cast<double>(group.rank());
    group.barrier();
    auto m = group.mean({r, 10 * r + 1, -3.0, 1e-300 * (r + 1)});
    m.push_back(static_cast<double>(group.mean({}).size()));
    return m;
  });
  expect_ranks_ok(results);
  for (const auto& r : results) {
    ASSERT_EQ(r.values.size(), 5u);
    EXPECT_DOUBLE_EQ(r.values[0], 0.5);
    EXPECT_DOUBLE_EQ(r.values[1], 6.0);
    EXPECT_DOUBLE_EQ(r.values[2], -3.0);
    EXPECT_DOUBLE_EQ(r.values[3], 1.5e-300);  // float64 end to end
    EXPECT_EQ(r.values[4], 0.0);
  }
}

// Parameters of mixed dtypes and sizes; index 4 never gets a gradient.
std::vector<torch::Tensor> gradient_parameters() {
  return {torch::zeros({7}).requires_grad_(),
          torch::zeros({3, 5}).requires_grad_(),
          torch::zeros({1000}).requires_grad_(),
          torch::zeros({4, 2}, torch::kDouble).requires_grad_(),
          torch::zeros({6}).requires_grad_(),
          torch::zeros({8}, torch::kBFloat16).requires_grad_(),
          torch::zeros({3}, torch::kDouble).requires_grad_()};
}

// The gradient rank `rank` gives parameter i: base_i * (rank + 1) + rank, so the mean over two
// ranks is 1.5 base_i + 0.5 (exact in every dtype used here).
torch::Tensor base_gradient(const torch::Tensor& p, int64_t i) {
  return (torch::arange(p.numel(), torch::kDouble) * 0.25 - static_cast<double>(i)).reshape(p.sizes());
}

void set_gradients(const std::vector<torch::Tensor>& params, int64_t rank) {
  for (size_t i = 0; i < params.size(); ++i) {
    if (i == 4) continue;
    auto g =
        (base_gradient(params[i], static_cast<int64_t>(i)) * static_cast<double>(rank + 1) + static_cast<double>(rank))
            .to(params[i].scalar_type());
    if (i == 1) g = g.t().contiguous().t();  // a non-contiguous gradient
    params[i].mutable_grad() = g;
  }
}

TEST(DistributedGloo, AverageGradientsOverBucketsAndDtypes) {
  SKIP_WITHOUT_GLOO();
  // 16 bytes: every bucket holds a few elements and the 1000-element tensor is a bucket alone;
  // 64 KiB: one bucket per dtype; 1 MiB default-like.
  const std::vector<int64_t> bucket_sizes{16, 64 << 10, 25 << 20};
  const auto results = run_ranks(2, [&](ProcessGroup& group) {
    std::vector<double> out;
    for (int64_t bytes : bucket_sizes) {
      auto params = gradient_parameters();
      set_gradients(params, group.rank());
      group.average_gradients(params, bytes);
      std::vector<torch::Tensor> grads;
      for (size_t i = 0; i < params.size(); ++i) {
        if (i == 4)
          out.push_back(params[i].grad().defined() ? 1.0 : 0.0);
        else
          grads.push_back(params[i].grad());
      }
      out.push_back(params[5].grad().scalar_type() == torch::kBFloat16 ? 1.0 : 0.0);
      const auto v = to_values(grads);
      out.insert(out.end(), v.begin(), v.end());
    }
    return out;
  });
  expect_ranks_ok(results);
  const auto params = gradient_parameters();
  std::vector<double> want;
  for (size_t s = 0; s < bucket_sizes.size(); ++s) {
    std::vector<torch::Tensor> grads;
    for (size_t i = 0; i < params.size(); ++i) {
      if (i == 4)
        want.push_back(0.0);  // still undefined
      else
        grads.push_back(base_gradient(params[i], static_cast<int64_t>(i)) * 1.5 + 0.5);
    }
    want.push_back(1.0);  // bf16 stays bf16
    const auto v = to_values(grads);
    want.insert(want.end(), v.begin(), v.end());
  }
  for (const auto& r : results) expect_near(r.values, want, 0.0, "average_gradients");
}

TEST(DistributedGloo, MismatchedGradientsAreAnErrorOnEveryRank) {
  SKIP_WITHOUT_GLOO();
  const auto results = run_ranks(2, [](ProcessGroup& group) {
    auto a = torch::zeros({4}).requires_grad_();
    auto b = torch::zeros({4}).requires_grad_();
    a.mutable_grad() = torch::ones({4});
    if (group.rank() == 0) b.mutable_grad() = torch::ones({4});
    group.average_gradients({a, b});
    return std::vector<double>{};
  });
  for (size_t r = 0; r < results.size(); ++r) {
    EXPECT_EQ(results[r].exit_code, 1) << "rank " << r;
    EXPECT_THAT(results[r].error, HasSubstr("the ranks' gradients differ")) << "rank " << r;
  }
}

// A small MLP and its data: 8 samples, 5 inputs, 3 outputs.
struct Problem {
  torch::Tensor x, y;
};
Problem make_problem() {
  torch::manual_seed(7);
  return {torch::randn({8, 5}), torch::randn({8, 3})};
}
torch::nn::Sequential make_model(uint64_t seed) {
  torch::manual_seed(seed);
  return torch::nn::Sequential(torch::nn::Linear(5, 8), torch::nn::Tanh(), torch::nn::Linear(8, 3));
}
void sgd_step(torch::nn::Sequential& model, const torch::Tensor& x, const torch::Tensor& y, ProcessGroup* group) {
  model->zero_grad();
  torch::mse_loss(model->forward(x), y).backward();
  auto params = model->parameters();
  if (group != nullptr) group->average_gradients(params, 64);  // several buckets
  torch::NoGradGuard no_grad;
  for (auto& p : params) p.sub_(0.1 * p.grad());
}

TEST(DistributedGloo, DataParallelEqualsFullBatch) {
  SKIP_WITHOUT_GLOO();
  const auto results = run_ranks(2, [](ProcessGroup& group) {
    const auto problem = make_problem();
    // Different initialisations per rank: the broadcast must make them rank 0's.
    auto model = make_model(100 + static_cast<uint64_t>(group.rank()));
    auto params = model->parameters();
    group.broadcast(params);
    const auto x = problem.x.narrow(0, group.rank() * 4, 4);
    const auto y = problem.y.narrow(0, group.rank() * 4, 4);
    for (int step = 0; step < 3; ++step) sgd_step(model, x, y, &group);
    return to_values(model->parameters());
  });
  expect_ranks_ok(results);
  const auto problem = make_problem();
  auto reference = make_model(100);
  const auto initial = to_values(reference->parameters());
  for (int step = 0; step < 3; ++step) sgd_step(reference, problem.x, problem.y, nullptr);
  const auto want = to_values(reference->parameters());
  for (const auto& r : results) expect_near(r.values, want, 1e-6, "parameters after 3 steps");
  // The comparison means something: training moved the parameters.
  double moved = 0;
  for (size_t i = 0; i < want.size(); ++i) moved = std::max(moved, std::abs(want[i] - initial[i]));
  EXPECT_GT(moved, 1e-3);
}

// The online probe on 2 ranks of 4 samples is the probe of 1 rank of 8 (its statistics are
// summed over the ranks), and so are the filter and the alignment loss built on it.
struct ProbeCase {
  static constexpr int64_t kBatch = 8, kTokens = 5, kDim = 12, kTeacherDim = 6, kActions = 3, kSteps = 4;
  torch::Tensor tokens, teacher, targets;  // [steps, 8, T, d], [steps, 8, T, d_t], [steps, 8, k]
  ProbeCase() {
    auto gen = at::make_generator<at::CPUGeneratorImpl>(11);
    tokens = torch::randn({kSteps, kBatch, kTokens, kDim}, gen);
    teacher = torch::randn({kSteps, kBatch, kTokens, kTeacherDim}, gen);
    targets = torch::randn({kSteps, kBatch, kActions}, gen);
  }
};

// For each step: the probe weight, the filtered residual of step 0's tokens, the probe MSE and
// L_align of the micro-batch (ranks: their share of the samples; L_align is a mean over samples,
// so two equal shares average to the whole batch's).
std::vector<double> probe_run(ProbeSolver solver, int64_t rank, int64_t world, ProcessGroup* group) {
  const ProbeCase c;
  ObjectiveOptions options;
  options.variant = Variant::kFiberTune;
  options.adapter_hidden = 16;
  options.probe.solver = solver;
  options.schedule.warmup_steps = 0;
  Objective objective(options, ProbeCase::kDim, ProbeCase::kTeacherDim, ProbeCase::kActions);
  if (group != nullptr) objective.probe()->set_reducer([group](std::vector<torch::Tensor>& t) { group->sum(t); });
  const int64_t share = ProbeCase::kBatch / world;
  std::vector<double> out;
  for (int64_t step = 0; step < ProbeCase::kSteps; ++step) {
    const auto part = [&](const torch::Tensor& t) { return t[step].narrow(0, rank * share, share); };
    const auto terms = objective.compute(part(c.tokens), part(c.teacher), part(c.targets), step);
    const RidgeFilter filter(objective.probe()->weight());
    for (const auto& t : {objective.probe()->weight(), filter.residual(c.tokens[0])})
      out.insert(out.end(), t.data_ptr<float>(), t.data_ptr<float>() + t.numel());
    out.push_back(terms.probe_mse.item<double>());
    auto align = terms.losses.align.to(torch::kDouble).reshape({1});
    if (group != nullptr) {
      std::vector<torch::Tensor> sum = {align};
      group->sum(sum);
      align = sum[0] / static_cast<double>(world);
    }
    out.push_back(align.item<double>());
  }
  return out;
}

TEST(DistributedGloo, TwoRanksOfFourHoldTheProbeOfOneRankOfEight) {
  SKIP_WITHOUT_GLOO();
  for (const ProbeSolver solver : {ProbeSolver::kRecursiveLeastSquares, ProbeSolver::kAdam}) {
    const auto results =
        run_ranks(2, [solver](ProcessGroup& group) { return probe_run(solver, group.rank(), 2, &group); });
    expect_ranks_ok(results);
    const auto want = probe_run(solver, 0, 1, nullptr);
    for (const auto& r : results) expect_near(r.values, want, 2e-5, std::string(probe_solver_name(solver)));
    // Without the reduction the ranks' probes differ: the comparison can tell.
    const auto alone = probe_run(solver, 0, 2, nullptr);
    double apart = 0;
    for (size_t i = 0; i < want.size(); ++i) apart = std::max(apart, std::abs(alone[i] - want[i]));
    EXPECT_GT(apart, 1e-2) << probe_solver_name(solver);
  }
}

TEST(DistributedGloo, RendezvousTimeoutNamesTheAddress) {
  SKIP_WITHOUT_GLOO();
  const int port = free_port();  // nobody hosts the store there
  ProcessPlacement placement{1, 2, 1, "127.0.0.1", port};
  DistributedOptions options;
  options.backend = "gloo";
  options.timeout_s = 1;
  EXPECT_THAT(error_of([&] { ProcessGroup(placement, options, torch::kCPU); }),
              HasSubstr("rendezvous at 127.0.0.1:" + std::to_string(port) + " (rank 1 of 2, connecting, timeout 1 s)"));
}

TEST(DistributedGloo, BusyPortNamesTheAddress) {
  SKIP_WITHOUT_GLOO();
  // Something else listens on the port rank 0 should host the store on.
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_ANY);
  ASSERT_EQ(::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)), 0);
  ASSERT_EQ(::listen(fd, 1), 0);
  socklen_t len = sizeof(addr);
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len);
  const int port = ntohs(addr.sin_port);
  ProcessPlacement placement{0, 2, 0, "127.0.0.1", port};
  DistributedOptions options;
  options.backend = "gloo";
  options.timeout_s = 1;
  EXPECT_THAT(error_of([&] { ProcessGroup(placement, options, torch::kCPU); }),
              HasSubstr("rendezvous at 127.0.0.1:" + std::to_string(port) + " (rank 0 of 2, hosting"));
  ::close(fd);
}

// ---------------------------------------------------------------- launch_workers

class LaunchTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() /
           ("fibertune_launch_" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()) + "_" +
            std::to_string(::getpid()));
    std::filesystem::remove_all(dir_);
    std::filesystem::create_directories(dir_);
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }

  // launch_workers on the test worker in `mode`, its stdout and stderr captured into out_/err_.
  int launch(const std::string& mode, const char* worker = FIBERTUNE_DISTRIBUTED_WORKER, int64_t nproc = 2) {
    LaunchOptions options;
    options.nproc_per_node = nproc;
    std::fflush(stdout);
    std::fflush(stderr);
    const int saved_out = ::dup(STDOUT_FILENO), saved_err = ::dup(STDERR_FILENO);
    const auto out_path = dir_ / "stdout.txt", err_path = dir_ / "stderr.txt";
    const int out = ::open(out_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    const int err = ::open(err_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    ::dup2(out, STDOUT_FILENO);
    ::dup2(err, STDERR_FILENO);
    int code = -1;
    std::string failure;
    try {
      code = launch_workers(options, {worker, mode, dir_.string()});
    } catch (const std::exception& e) {
      failure = e.what();
    }
    ::dup2(saved_out, STDOUT_FILENO);
    ::dup2(saved_err, STDERR_FILENO);
    for (int fd : {saved_out, saved_err, out, err}) ::close(fd);
    EXPECT_EQ(failure, "");
    out_ = testing::read_bytes(out_path);
    err_ = testing::read_bytes(err_path);
    return code;
  }

  std::filesystem::path dir_;
  std::string out_, err_;
};

TEST_F(LaunchTest, WorkersSeeTheirPlaceAndOutputIsPrefixed) {
  ScopedEnv env({{"RANK", std::nullopt}, {"MASTER_PORT", "1"}});  // the launcher's own values win
  EXPECT_FALSE(is_launched_worker());
  ASSERT_EQ(launch("env"), 0) << err_;
  const auto rank0 = testing::read_bytes(dir_ / "rank_0.txt"), rank1 = testing::read_bytes(dir_ / "rank_1.txt");
  std::istringstream s0(rank0), s1(rank1);
  std::string r0, w0, l0, lw0, a0, p0, r1, w1, l1, lw1, a1, p1;
  s0 >> r0 >> w0 >> l0 >> lw0 >> a0 >> p0;
  s1 >> r1 >> w1 >> l1 >> lw1 >> a1 >> p1;
  EXPECT_EQ(r0 + w0 + l0 + lw0, "0202");
  EXPECT_EQ(r1 + w1 + l1 + lw1, "1212");
  EXPECT_EQ(a0, "127.0.0.1");
  EXPECT_EQ(a1, "127.0.0.1");
  EXPECT_EQ(p0, p1);  // one port for both, chosen free (not the inherited 1)
  EXPECT_NE(p0, "1");
  EXPECT_GT(std::stoi(p0), 0);
  // Whole lines (the ranks' lines interleave, never their characters), prefixed for rank 1
  // only, each rank's in order; an unterminated last line is completed.
  const auto lines = [](const std::string& text) {
    std::vector<std::string> out;
    std::istringstream in(text);
    for (std::string line; std::getline(in, line);) out.push_back(line);
    return out;
  };
  EXPECT_THAT(lines(out_), ::testing::UnorderedElementsAre("hello from 0", "second line 0", "[rank 1] hello from 1",
                                                           "[rank 1] second line 1"));
  EXPECT_LT(out_.find("hello from 0"), out_.find("second line 0"));
  EXPECT_LT(out_.find("[rank 1] hello from 1"), out_.find("[rank 1] second line 1"));
  EXPECT_EQ(out_.back(), '\n');
  EXPECT_THAT(lines(err_), ::testing::UnorderedElementsAre("note 0", "[rank 1] note 1"));
}

TEST_F(LaunchTest, AFailingWorkersCodeIsReturnedAndTheOthersAreStopped) {
  EXPECT_EQ(launch("fail"), 3) << err_;
  // Rank 0 sleeps 30 s before writing this; it was stopped first.
  EXPECT_FALSE(std::filesystem::exists(dir_ / "finished_0"));
}

TEST_F(LaunchTest, SigtermIsForwarded) {
  // Once both workers run, this process gets SIGTERM; the launcher forwards it and reports it.
  std::thread sender([this] {
    for (int i = 0; i < 300; ++i) {
      if (std::filesystem::exists(dir_ / "started_0") && std::filesystem::exists(dir_ / "started_1")) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    ::kill(::getpid(), SIGTERM);
  });
  const int code = launch("sleep");
  sender.join();
  EXPECT_EQ(code, 128 + SIGTERM);
  EXPECT_FALSE(std::filesystem::exists(dir_ / "finished_0"));
  EXPECT_FALSE(std::filesystem::exists(dir_ / "finished_1"));
}

TEST_F(LaunchTest, WorkersFormAGlooGroup) {
  SKIP_WITHOUT_GLOO();
  ASSERT_EQ(launch("mean", FIBERTUNE_DISTRIBUTED_GLOO_WORKER), 0) << err_;
  for (const char* rank : {"0", "1"}) {
    std::ifstream in(dir_ / ("mean_" + std::string(rank) + ".txt"));
    double a = -1, b = -1;
    in >> a >> b;
    EXPECT_DOUBLE_EQ(a, 0.5) << "rank " << rank;
    EXPECT_DOUBLE_EQ(b, 1.0) << "rank " << rank;
  }
}

TEST(Launch, OptionsAreValidated) {
  const auto launch_error = [](LaunchOptions o, std::vector<std::string> argv) {
    return error_of([&] { launch_workers(o, argv); });
  };
  LaunchOptions zero;
  zero.nproc_per_node = 0;
  EXPECT_THAT(launch_error(zero, {"true"}), HasSubstr("--nproc-per-node=0"));
  LaunchOptions nodes;
  nodes.nnodes = 2;
  EXPECT_THAT(launch_error(nodes, {"true"}), HasSubstr("--master-port=0 (a free local port) works on one node only"));
  nodes.master_port = 29400;
  nodes.node_rank = 2;
  EXPECT_THAT(launch_error(nodes, {"true"}), HasSubstr("--node-rank=2 must be in 0..1"));
  EXPECT_THAT(launch_error(LaunchOptions{}, {}), HasSubstr("no program to run"));
  EXPECT_THAT(launch_error(LaunchOptions{}, {"/nonexistent/fibertune-worker"}),
              HasSubstr("program '/nonexistent/fibertune-worker' is not an executable file"));
}

TEST(Launch, IsLaunchedWorkerReadsRank) {
  {
    ScopedEnv env({{"RANK", "0"}});
    EXPECT_TRUE(is_launched_worker());
  }
  ScopedEnv env({{"RANK", std::nullopt}});
  EXPECT_FALSE(is_launched_worker());
}

}  // namespace
}  // namespace fibertune
