// Local multi-process launch (torchrun's role): starts one worker process per device of this
// node, running this same program with the same arguments, each told its place through
// RANK, WORLD_SIZE, LOCAL_RANK, LOCAL_WORLD_SIZE, MASTER_ADDR and MASTER_PORT (train/distributed.h
// reads them). Several nodes each run the launcher with the same --nnodes, --master-addr and
// --master-port and their own --node-rank.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace fibertune {

struct LaunchOptions {
  int64_t nproc_per_node = 1;
  int64_t nnodes = 1;
  int64_t node_rank = 0;
  std::string master_addr = "127.0.0.1";
  int64_t master_port = 0;  // 0: a free port chosen on this node (single-node runs only)
};

// Whether this process is a launched worker (RANK is set): the CLI then runs the job itself
// instead of launching again.
bool is_launched_worker();

// Runs `argv` (argv[0] the program; resolved through /proc/self/exe when it is this program)
// nproc_per_node times with the environment above, forwards SIGINT/SIGTERM to the workers,
// stops the others when one fails, and returns the first non-zero exit status (0 when all
// succeed). Worker output goes to this process's stdout/stderr, each line prefixed "[rank N] "
// except rank 0's (whole lines; an unterminated last line is completed). Each worker runs in a
// process group of its own (so a terminal's Ctrl-C reaches it once, through the launcher) and
// gets SIGTERM if the launcher dies. Workers being stopped get SIGKILL after 10 s. A worker
// killed by signal S counts as status 128 + S; a forwarded SIGINT/SIGTERM makes the result
// 128 + that signal. Without OMP_NUM_THREADS in the environment, workers get
// cores / nproc_per_node each (so CPU workers do not oversubscribe the cores). Throws
// fibertune::Error on invalid options (naming them) or when a worker cannot be started.
int launch_workers(const LaunchOptions& options, const std::vector<std::string>& argv);

}  // namespace fibertune
