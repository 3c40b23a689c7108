#include "serve/websocket_client.h"

#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>

#include "core/error.h"

namespace fibertune::serve {
namespace {

namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
namespace net = boost::asio;
using tcp = net::ip::tcp;

tcp::resolver::results_type resolve(net::io_context& ioc, const std::string& host, uint16_t port) {
  beast::error_code ec;
  tcp::resolver resolver(ioc);
  auto results = resolver.resolve(host, std::to_string(port), ec);
  check(!ec, "serve client: cannot resolve ", host, " (", ec.message(), ")");
  return results;
}

}  // namespace

WsUrl parse_ws_url(std::string_view url) {
  constexpr std::string_view scheme = "ws://";
  check(url.starts_with(scheme), "serve client: '", url, "' is not a ws://HOST:PORT address");
  std::string_view rest = url.substr(scheme.size());
  WsUrl u;
  const auto slash = rest.find('/');
  if (slash != std::string_view::npos) {
    u.path = std::string(rest.substr(slash));
    rest = rest.substr(0, slash);
  }
  const auto colon = rest.rfind(':');
  u.host = std::string(rest.substr(0, colon));
  if (colon != std::string_view::npos) {
    const auto port = rest.substr(colon + 1);
    int value = 0;
    for (char c : port) {
      check(c >= '0' && c <= '9' && value <= 65535, "serve client: '", url, "' has a bad port");
      value = value * 10 + (c - '0');
    }
    check(!port.empty() && value >= 1 && value <= 65535, "serve client: '", url, "' has a bad port");
    u.port = static_cast<uint16_t>(value);
  }
  check(!u.host.empty(), "serve client: '", url, "' names no host");
  return u;
}

struct WebsocketClient::Impl {
  net::io_context ioc;
  websocket::stream<tcp::socket> ws{ioc};
  beast::flat_buffer buffer;
};

WebsocketClient::WebsocketClient(std::string_view url, uint64_t max_frame_bytes) : impl_(std::make_unique<Impl>()) {
  const WsUrl u = parse_ws_url(url);
  beast::error_code ec;
  net::connect(impl_->ws.next_layer(), resolve(impl_->ioc, u.host, u.port), ec);
  check(!ec, "serve client: cannot connect to ", url, " (", ec.message(), ")");
  impl_->ws.next_layer().set_option(tcp::no_delay(true), ec);
  impl_->ws.read_message_max(max_frame_bytes);
  impl_->ws.binary(true);
  // One frame per message, masked in 256 KiB pieces (Beast's defaults, 4 KiB fragments, cost a
  // server read and a client write per 4 KiB of image).
  impl_->ws.auto_fragment(false);
  impl_->ws.write_buffer_bytes(256 * 1024);
  impl_->ws.control_callback([this](websocket::frame_type kind, beast::string_view) {
    if (kind == websocket::frame_type::pong) last_pong_ = std::chrono::steady_clock::now();
  });
  impl_->ws.handshake(u.host + ":" + std::to_string(u.port), u.path, ec);
  check(!ec, "serve client: the websocket handshake with ", url, " failed (", ec.message(), ")");
  const Frame first = receive();
  check(!first.text, "serve client: ", url, " sent text instead of its metadata: ", first.data);
  metadata_ = first.data;
}

WebsocketClient::~WebsocketClient() {
  beast::error_code ignored;
  if (impl_->ws.is_open()) impl_->ws.close(websocket::close_code::normal, ignored);
}

void WebsocketClient::send(std::string_view frame, bool text) {
  beast::error_code ec;
  impl_->ws.text(text);
  impl_->ws.write(net::buffer(frame.data(), frame.size()), ec);
  check(!ec, "serve client: sending a frame failed (", ec.message(), ")");
}

WebsocketClient::Frame WebsocketClient::receive() {
  beast::error_code ec;
  impl_->buffer.clear();
  impl_->ws.read(impl_->buffer, ec);
  if (ec) {
    const auto& reason = impl_->ws.reason();
    fail("serve client: the connection closed (", ec.message(),
         reason.code
             ? ", code " + std::to_string(reason.code) + ": " + std::string(reason.reason.data(), reason.reason.size())
             : std::string(),
         ")");
  }
  return {impl_->ws.got_text(), beast::buffers_to_string(impl_->buffer.data())};
}

std::string WebsocketClient::request(std::string_view frame) {
  send(frame);
  Frame reply = receive();
  check(!reply.text, "serve client: the server answered with an error: ", reply.data);
  return std::move(reply.data);
}

void WebsocketClient::ping() {
  beast::error_code ec;
  impl_->ws.ping({}, ec);
  check(!ec, "serve client: ping failed (", ec.message(), ")");
}

int WebsocketClient::close_code() const { return impl_->ws.reason().code; }

std::pair<int, std::string> http_get(const std::string& host, uint16_t port, const std::string& path) {
  net::io_context ioc;
  beast::tcp_stream stream(ioc);
  beast::error_code ec;
  stream.connect(resolve(ioc, host, port), ec);
  check(!ec, "serve client: cannot connect to ", host, ":", port, " (", ec.message(), ")");
  http::request<http::empty_body> request(http::verb::get, path, 11);
  request.set(http::field::host, host);
  http::write(stream, request, ec);
  check(!ec, "serve client: GET ", path, " failed (", ec.message(), ")");
  beast::flat_buffer buffer;
  http::response<http::string_body> response;
  http::read(stream, buffer, response, ec);
  check(!ec, "serve client: reading the answer to GET ", path, " failed (", ec.message(), ")");
  return {static_cast<int>(response.result_int()), response.body()};
}

}  // namespace fibertune::serve
