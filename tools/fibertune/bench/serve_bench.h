// `fibertune serve bench`: the openpi protocol's cost and a served policy's throughput, on
// loopback, measured side by side in one run.
//
// 1. Protocol overhead: a null policy (zeros, no compute) behind the full server; each request
//    carries two 224 x 224 x 3 uint8 images and an 8-D state (openpi's LIBERO message), so the
//    round trip is encode + websocket + decode + queue + encode + websocket + decode.
//    Target: p50 <= 1 ms on 2 cores.
// 2. A checkpoint (default: the shipped pi05-mini base) with 1 and N clients, each in lock
//    step, with batching off (--max-batch 1) and on (--max-batch N).
#pragma once

#include <filesystem>
#include <string>

namespace fibertune {

struct ServeBenchOptions {
  std::filesystem::path checkpoint;  // empty: the shipped base policy
  int requests = 200;                // per client, null policy
  int model_requests = 25;           // per client, the checkpoint
  int clients = 8;                   // the larger client count
  int batch_timeout_ms = 2;
  std::filesystem::path json_path;
};

// Prints the measurements to stdout; writes JSON when json_path is set.
void run_serve_bench(const ServeBenchOptions& options);

}  // namespace fibertune
