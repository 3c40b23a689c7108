// openpi's remote-policy transport (ref: openpi src/openpi/serving/websocket_policy_server.py):
// an RFC 6455 websocket server (Boost.Beast) without permessage-deflate, subprotocols or
// paths. After the upgrade it sends one binary frame (the policy's metadata), then answers each
// binary frame with one binary frame, in order. `GET /healthz` is answered 200 "OK\n" without
// an upgrade.
//
// Errors (a text frame, a frame over max_frame_bytes, or a Handler error) are sent as one text
// frame with the message, then the connection is closed with code 1011, as openpi does; every
// other connection goes on.
//
// The network threads never wait for inference: a Handler queues each request and answers
// later, while the session keeps reading, so pings are answered and /healthz served during a
// long inference (openpi runs policy.infer inside its event loop; openpi#717).
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>

namespace fibertune::serve {

struct ServerOptions {
  std::string host = "127.0.0.1";
  uint16_t port = 8000;  // 0: any free port (see port())
  uint64_t max_frame_bytes = uint64_t{64} << 20;
  int threads = 2;  // network threads
};

struct Request {
  std::string frame;
  // Time from the previous frame's arrival to its reply being handed to the socket, on this
  // connection (openpi's server_timing.prev_total_ms); absent for a connection's first request.
  std::optional<double> prev_total_ms;
};

struct Response {
  std::string frame;  // binary reply
  std::string error;  // non-empty: sent as text, then close 1011
};
using Respond = std::function<void(Response)>;

class Handler {
 public:
  virtual ~Handler() = default;
  // Called on a network thread for each binary frame; must return without waiting for
  // inference, and call `respond` exactly once, from any thread.
  virtual void handle(Request request, Respond respond) = 0;
};

class WebsocketServer {
 public:
  // Binds and listens. Throws fibertune::Error when the address cannot be bound.
  WebsocketServer(const ServerOptions& options, std::string metadata, Handler& handler);
  ~WebsocketServer();
  WebsocketServer(const WebsocketServer&) = delete;
  WebsocketServer& operator=(const WebsocketServer&) = delete;

  // The bound port (the chosen one when options.port is 0).
  uint16_t port() const;
  // Serves on options.threads threads (the caller's among them) until stop(), then returns
  // once every connection has ended.
  void run();
  // Stops accepting; each connection finishes its request in flight, then closes (1001).
  // Thread-safe.
  void stop();
  // stop() on SIGINT or SIGTERM (call before run()).
  void stop_on_signals();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace fibertune::serve
