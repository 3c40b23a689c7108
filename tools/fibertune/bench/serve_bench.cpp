#include "bench/serve_bench.h"

#include <algorithm>
#include <chrono>
#include <memory>
#include <thread>
#include <vector>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "bench/timing.h"
#include "core/assets.h"
#include "core/atomic_file.h"
#include "serve/model_service.h"
#include "serve/policy_service.h"
#include "serve/websocket_client.h"

namespace fibertune {
namespace {

using serve::Batcher;
using serve::BatchPolicy;
using serve::PolicyQuery;
using serve::PolicyReply;

// Zeros at once: what remains is the protocol.
class NullPolicy : public BatchPolicy {
 public:
  std::vector<PolicyReply> infer(const std::vector<const PolicyQuery*>& queries) override {
    return std::vector<PolicyReply>(queries.size(), PolicyReply{std::vector<float>(10 * 7, 0.0f), 10, 7, 0.0, {}});
  }
};

eval::Observation libero_like_observation(int64_t state_dim, const std::vector<std::string>& cameras) {
  eval::Observation obs;
  obs.task = "pick up the black bowl between the plate and the ramekin and place it on the plate";
  obs.state.assign(static_cast<size_t>(state_dim), 0.25f);
  for (size_t c = 0; c < cameras.size(); ++c) {
    eval::Image image{224, 224, std::vector<uint8_t>(224 * 224 * 3)};
    for (size_t i = 0; i < image.rgb.size(); ++i) image.rgb[i] = static_cast<uint8_t>((i * 7 + c * 31) & 0xff);
    obs.images[cameras[c]] = std::move(image);
  }
  return obs;
}

struct Round {
  double p50_ms = 0, p99_ms = 0, requests_per_second = 0;
  int64_t errors = 0;
};

// `clients` lock-step clients, `requests` each, against a server on `port`.
Round load(uint16_t port, int clients, int requests, const std::string& frame) {
  std::vector<std::vector<double>> latencies(static_cast<size_t>(clients));
  std::vector<int64_t> errors(static_cast<size_t>(clients), 0);
  const double wall = bench::seconds([&] {
    std::vector<std::thread> threads;
    for (int c = 0; c < clients; ++c)
      threads.emplace_back([&, c] {
        serve::WebsocketClient client("ws://127.0.0.1:" + std::to_string(port));
        for (int r = 0; r < requests; ++r) {
          const double s = bench::seconds([&] {
            try {
              client.request(frame);
            } catch (const std::exception&) {
              ++errors[static_cast<size_t>(c)];
            }
          });
          latencies[static_cast<size_t>(c)].push_back(1e3 * s);
        }
      });
    for (auto& t : threads) t.join();
  });
  std::vector<double> all;
  Round out;
  for (size_t c = 0; c < latencies.size(); ++c) {
    all.insert(all.end(), latencies[c].begin(), latencies[c].end());
    out.errors += errors[c];
  }
  std::sort(all.begin(), all.end());
  out.p50_ms = all[all.size() / 2];
  out.p99_ms = all[std::min(all.size() - 1, all.size() * 99 / 100)];
  out.requests_per_second = static_cast<double>(all.size()) / wall;
  return out;
}

// A server with `policies` behind the protocol for the duration of `body(port)`.
template <typename Body>
void with_server(std::vector<std::unique_ptr<BatchPolicy>> policies, const serve::BatcherOptions& batching,
                 const serve::ObsMap& map, const serve::PolicyInputs& inputs, const std::string& metadata, Body body) {
  Batcher batcher(std::move(policies), batching);
  serve::PolicyService service(map, inputs, batcher);
  serve::ServerOptions so;
  so.port = 0;
  serve::WebsocketServer server(so, metadata, service);
  std::thread loop([&] { server.run(); });
  body(server.port());
  server.stop();
  loop.join();
}

nlohmann::json row(const std::string& what, int clients, int64_t max_batch, const Round& r) {
  fmt::print("  {:<34} clients {}  max_batch {:<2}  p50 {:8.3f} ms  p99 {:8.3f} ms  {:8.1f} req/s  errors {}\n", what,
             clients, static_cast<long long>(max_batch), r.p50_ms, r.p99_ms, r.requests_per_second,
             static_cast<long long>(r.errors));
  return {{"what", what},       {"clients", clients}, {"max_batch", max_batch},
          {"p50_ms", r.p50_ms}, {"p99_ms", r.p99_ms}, {"requests_per_second", r.requests_per_second},
          {"errors", r.errors}};
}

}  // namespace

void run_serve_bench(const ServeBenchOptions& o) {
  nlohmann::json rows = nlohmann::json::array();
  fmt::print("serve bench: loopback; {} requests per client (null policy), {} (checkpoint)\n", o.requests,
             o.model_requests);

  const std::vector<std::string> cameras = {"front", "wrist"};
  const auto libero = serve::obs_map("libero", {});
  const std::string null_frame = serve::encode_message(
      serve::observation_message(libero_like_observation(8, cameras), libero, cameras, std::nullopt));
  std::vector<std::unique_ptr<BatchPolicy>> null_policies;
  null_policies.push_back(std::make_unique<NullPolicy>());
  with_server(std::move(null_policies), {}, libero, {cameras, 8}, "\x80", [&](uint16_t port) {
    rows.push_back(row("protocol (null policy, 2x224x224x3)", 1, 1, load(port, 1, o.requests, null_frame)));
  });

  const auto checkpoint =
      o.checkpoint.empty() ? asset_path("pi05_mini_sim_base/config.json").parent_path() : o.checkpoint;
  for (const int64_t max_batch : {int64_t{1}, static_cast<int64_t>(o.clients)}) {
    std::vector<std::unique_ptr<BatchPolicy>> policies;
    auto model = std::make_unique<serve::ModelBatchPolicy>(checkpoint, eval::ModelPolicyOptions{}, 0);
    const auto inputs = model->inputs();
    const auto map = serve::obs_map("lerobot", model->camera_keys());
    const std::string metadata = model->metadata("lerobot", max_batch);
    const std::string frame = serve::encode_message(serve::observation_message(
        libero_like_observation(inputs.state_dim, inputs.camera_names), map, inputs.camera_names, std::nullopt));
    const std::string name = model->model().policy().config_name();
    policies.push_back(std::move(model));
    serve::BatcherOptions batching{max_batch, std::chrono::milliseconds(max_batch > 1 ? o.batch_timeout_ms : 0)};
    with_server(std::move(policies), batching, map, inputs, metadata, [&](uint16_t port) {
      for (const int clients : {1, o.clients}) {
        if (clients == 1 && max_batch > 1) continue;  // one lock-step client never fills a batch
        rows.push_back(row(name + " (" + checkpoint.filename().string() + ")", clients, max_batch,
                           load(port, clients, o.model_requests, frame)));
      }
    });
  }
  if (!o.json_path.empty()) write_file_atomically(o.json_path, nlohmann::json{{"rows", rows}}.dump(2) + "\n");
}

}  // namespace fibertune
