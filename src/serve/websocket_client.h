// The client side of openpi's remote-policy transport (ref: openpi
// packages/openpi-client/src/openpi_client/websocket_client_policy.py): connect, read the
// server's metadata frame, then one binary request and one reply at a time. A text frame from
// the server is an error message. Synchronous (Boost.Beast), one connection per object.
#pragma once

#include <chrono>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <utility>

namespace fibertune::serve {

// ws://HOST:PORT[/PATH]
struct WsUrl {
  std::string host;
  uint16_t port = 80;
  std::string path = "/";
};
// Throws fibertune::Error on anything but ws://host:port[/path] (wss is not supported).
WsUrl parse_ws_url(std::string_view url);

class WebsocketClient {
 public:
  struct Frame {
    bool text = false;
    std::string data;
  };

  // Connects, upgrades and reads the metadata frame. Throws fibertune::Error ("serve client:
  // ...") when the server cannot be reached or does not speak the protocol.
  explicit WebsocketClient(std::string_view url, uint64_t max_frame_bytes = uint64_t{64} << 20);
  ~WebsocketClient();
  WebsocketClient(const WebsocketClient&) = delete;
  WebsocketClient& operator=(const WebsocketClient&) = delete;

  const std::string& metadata() const { return metadata_; }

  // Sends `frame` (binary) and returns the binary reply. Throws fibertune::Error carrying the
  // server's text when it answers with a text frame, or when the connection closes.
  std::string request(std::string_view frame);

  // Lower level (tests): one frame each way; receive() throws fibertune::Error once the server
  // has closed (with its close code and reason in the message; see close_code()).
  void send(std::string_view frame, bool text = false);
  Frame receive();
  // Sends a ping; its pong is seen while the next receive() waits.
  void ping();
  std::optional<std::chrono::steady_clock::time_point> last_pong() const { return last_pong_; }
  // The server's close code, once it has closed (0 before).
  int close_code() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  std::string metadata_;
  std::optional<std::chrono::steady_clock::time_point> last_pong_;
};

// GET http://host:port/path: the status code and the body. Throws fibertune::Error when the
// server cannot be reached.
std::pair<int, std::string> http_get(const std::string& host, uint16_t port, const std::string& path);

}  // namespace fibertune::serve
