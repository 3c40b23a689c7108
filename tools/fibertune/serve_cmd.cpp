// `fibertune serve`: a trained policy behind openpi's websocket protocol, for openpi's LIBERO
// example, CALVIN or LeRobot clients and real arms (serve/websocket_server.h); `serve bench`
// measures the protocol and the served policy (bench/serve_bench.h).
#include <chrono>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include "bench/serve_bench.h"
#include "commands.h"
#include "core/error.h"

#if FIBERTUNE_HAVE_SERVE
#include "serve/model_service.h"
#include "serve/policy_service.h"
#include "serve/websocket_server.h"
#endif

namespace fibertune::cli {
namespace {

struct ServeArgs {
  std::string checkpoint;
  std::string host = "127.0.0.1";
  int port = 8000;
  std::string obs_map = "lerobot";
  std::string device = "cpu";
  std::string dtype;
  std::string stats;
  std::string tokenizer;
  int64_t max_batch = 1;
  int batch_timeout_ms = 2;
  int workers = 1;
  int threads = 2;
  uint64_t max_frame_bytes = uint64_t{64} << 20;
};

#if !FIBERTUNE_HAVE_SERVE
[[noreturn]] void unavailable() {
  fail(
      "'fibertune serve' is not available: it was built without Boost.Beast or msgpack-cxx (Debian: "
      "libboost-dev libmsgpack-cxx-dev; then rebuild)");
}
#endif

#if FIBERTUNE_HAVE_SERVE
void run_serve(const ServeArgs& a) {
  check(!a.checkpoint.empty(), "serve: --checkpoint DIR is required");
  check(a.port >= 0 && a.port <= 65535, "serve: --port must be in 0 .. 65535");
  check(a.workers >= 1, "serve: --workers must be >= 1");
  std::vector<std::unique_ptr<serve::BatchPolicy>> policies;
  std::unique_ptr<serve::ModelBatchPolicy> first;
  for (int w = 0; w < a.workers; ++w) {
    auto model = std::make_unique<serve::ModelBatchPolicy>(
        a.checkpoint, eval::ModelPolicyOptions{a.device, a.dtype, a.stats, a.tokenizer}, static_cast<uint64_t>(w));
    // The warm-up inference of each replica, before the port opens.
    const auto warm = model->warm_up_query();
    model->infer({&warm});
    policies.push_back(std::move(model));
  }
  auto& model = static_cast<serve::ModelBatchPolicy&>(*policies.front());
  const auto map = serve::obs_map(a.obs_map, model.camera_keys());
  const auto inputs = model.inputs();
  const std::string metadata = model.metadata(map.name, a.max_batch);
  const std::string name = model.model().name();
  serve::Batcher batcher(std::move(policies), {a.max_batch, std::chrono::milliseconds(a.batch_timeout_ms)});
  serve::PolicyService service(map, inputs, batcher);
  serve::ServerOptions so{a.host, static_cast<uint16_t>(a.port), a.max_frame_bytes, a.threads};
  serve::WebsocketServer server(so, metadata, service);
  server.stop_on_signals();
  std::string images;
  for (const auto& k : map.image_keys) images += (images.empty() ? "" : ", ") + k;
  std::cout << "serve: " << name << " on ws://" << a.host << ":" << server.port() << " (observation map " << map.name
            << ": images " << images << ", state " << map.state_key << ", prompt " << map.prompt_key << "; "
            << a.workers << " worker(s), max batch " << a.max_batch << ")" << std::endl;
  server.run();
  std::cout << "serve: stopped" << std::endl;
}
#endif

}  // namespace

void register_serve(CLI::App& app, Action& action) {
  static ServeArgs args;
  auto* s = app.add_subcommand("serve", "Serve a trained policy over openpi's websocket protocol");
  s->add_option("--checkpoint", args.checkpoint,
                "The policy: a run directory, a step directory, an exported folder, a shipped asset or a LeRobot "
                "policy folder (with --stats)");
  s->add_option("--stats", args.stats, "A LeRobot policy folder's dataset statistics (DATASET/meta/stats.json)");
  s->add_option("--tokenizer", args.tokenizer, "A SentencePiece model replacing the policy's (PaliGemma's for pi05)");
  s->add_option("--host", args.host, "Address to bind (0.0.0.0: every interface)")->capture_default_str();
  s->add_option("--port", args.port, "Port (0: any free one, printed)")->capture_default_str();
  s->add_option("--obs-map", args.obs_map, "Observation keys: libero, calvin, lerobot or a JSON file")
      ->capture_default_str();
  s->add_option("--device", args.device, "cpu, cuda or cuda:N")->capture_default_str();
  s->add_option("--dtype", args.dtype, "float32 or bfloat16 (default: the checkpoint's)");
  s->add_option("--max-batch", args.max_batch, "Queries of several clients run together, at most this many")
      ->capture_default_str();
  s->add_option("--batch-timeout-ms", args.batch_timeout_ms, "How long a batch waits to fill")->capture_default_str();
  s->add_option("--workers", args.workers, "Inference workers, each with its own copy of the policy")
      ->capture_default_str();
  s->add_option("--threads", args.threads, "Network threads")->capture_default_str();
  s->add_option("--max-frame-bytes", args.max_frame_bytes, "Largest frame a client may send")->capture_default_str();
  s->require_subcommand(0, 1);
  s->callback([&action, s] {
    if (!s->get_subcommands().empty()) return;
    action = [] {
#if FIBERTUNE_HAVE_SERVE
      run_serve(args);
#else
      unavailable();
#endif
    };
  });

  static ServeBenchOptions bench;
  static std::string bench_checkpoint, bench_json;
  auto* b = s->add_subcommand("bench", "Protocol overhead (null policy) and a served policy's requests/s, loopback");
  b->add_option("--checkpoint", bench_checkpoint, "The policy (default: the shipped pi05-mini base)");
  b->add_option("--requests", bench.requests, "Requests per client, null policy")->capture_default_str();
  b->add_option("--model-requests", bench.model_requests, "Requests per client, the checkpoint")->capture_default_str();
  b->add_option("--clients", bench.clients, "The larger client count (and batch size)")->capture_default_str();
  b->add_option("--batch-timeout-ms", bench.batch_timeout_ms, "How long a batch waits to fill")->capture_default_str();
  b->add_option("--json", bench_json, "Also write the measurements to this file");
  b->callback([&action] {
    action = [] {
#if FIBERTUNE_HAVE_SERVE
      bench.checkpoint = bench_checkpoint;
      bench.json_path = bench_json;
      run_serve_bench(bench);
#else
      unavailable();
#endif
    };
  });
}

}  // namespace fibertune::cli
