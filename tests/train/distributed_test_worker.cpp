// The worker that distributed_test starts through launch_workers. Built twice: without LibTorch
// (distributed_test_worker: env, fail, sleep; it starts in milliseconds) and with it
// (distributed_test_gloo_worker, FIBERTUNE_WORKER_WITH_TORCH: mean). Usage:
//   distributed_test_worker env <dir>   writes <dir>/rank_<RANK>.txt with the launch variables,
//                                       prints a line to stdout and one to stderr, exits 0
//   distributed_test_worker fail <dir>  rank 1 exits 3 at once; the others write started_<RANK>,
//                                       sleep 30 s, then write finished_<RANK>
//   distributed_test_worker sleep <dir> every rank writes started_<RANK>, sleeps 30 s, writes
//                                       finished_<RANK>
//   distributed_test_worker mean <dir>  joins the Gloo group from the environment and writes
//                                       <dir>/mean_<RANK>.txt with mean({RANK, 2 * RANK})
#if defined(FIBERTUNE_WORKER_WITH_TORCH)
#include "train/distributed.h"
#endif

#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <exception>
#include <fstream>
#include <iostream>
#include <string>
#include <thread>

namespace {

std::string env(const char* name) {
  const char* value = std::getenv(name);
  return value == nullptr ? "<unset>" : value;
}

void touch(const std::string& path, const std::string& text = "") { std::ofstream(path) << text; }

// Sleeps in short steps so that a signal ends it promptly under any disposition.
void sleep_seconds(int seconds) {
  for (int i = 0; i < seconds * 10; ++i) std::this_thread::sleep_for(std::chrono::milliseconds(100));
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 3) {
    std::cerr << "usage: distributed_test_worker env|fail|sleep|mean <dir>\n";
    return 2;
  }
  const std::string mode = argv[1];
  const std::string dir = argv[2];
  const std::string rank = env("RANK");
  try {
    if (mode == "env") {
      touch(dir + "/rank_" + rank + ".txt", rank + " " + env("WORLD_SIZE") + " " + env("LOCAL_RANK") + " " +
                                                env("LOCAL_WORLD_SIZE") + " " + env("MASTER_ADDR") + " " +
                                                env("MASTER_PORT") + "\n");
      std::cout << "hello from " << rank << "\n"
                << "second line " << rank << std::flush;  // no final newline
      std::cerr << "note " << rank << "\n";
      return 0;
    }
    if (mode == "fail" || mode == "sleep") {
      if (mode == "fail" && rank == "1") return 3;
      touch(dir + "/started_" + rank);
      sleep_seconds(30);
      touch(dir + "/finished_" + rank);
      return 0;
    }
#if defined(FIBERTUNE_WORKER_WITH_TORCH)
    if (mode == "mean") {
      const auto placement = fibertune::placement_from_environment();
      fibertune::DistributedOptions options;
      options.backend = "gloo";
      options.timeout_s = 60;
      fibertune::ProcessGroup group(placement, options, torch::kCPU);
      const double r = static_cast<double>(placement.rank);
      const auto m = group.mean({r, 2 * r});
      touch(dir + "/mean_" + rank + ".txt", std::to_string(m[0]) + " " + std::to_string(m[1]) + "\n");
      return 0;
    }
#endif
  } catch (const std::exception& e) {
    std::cerr << "error: " << e.what() << "\n";
    return 1;
  }
  std::cerr << "unknown mode " << mode << "\n";
  return 2;
}
