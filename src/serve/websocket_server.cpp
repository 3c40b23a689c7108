#include "serve/websocket_server.h"

#include <boost/asio/signal_set.hpp>
#include <boost/asio/strand.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>

#include <atomic>
#include <chrono>
#include <deque>
#include <mutex>
#include <thread>
#include <vector>

#include "core/error.h"
#include "core/log.h"

namespace fibertune::serve {
namespace {

namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
namespace net = boost::asio;
using tcp = net::ip::tcp;
using Clock = std::chrono::steady_clock;

// openpi's close reason after an error text.
constexpr const char* kErrorReason = "Internal server error. Traceback included in previous frame.";
constexpr size_t kReadChunk = 64 * 1024;
// Frames a connection may send ahead of its replies: the protocol is lock-step (one), so more
// than a few is a client that would otherwise fill the server's memory with queued frames.
constexpr size_t kMaxQueuedFrames = 4;

class WsSession;

// What every session shares with the server.
struct Shared {
  Shared(Handler& h, std::string m, uint64_t max) : handler(h), metadata(std::move(m)), max_frame_bytes(max) {}
  Handler& handler;
  std::string metadata;
  uint64_t max_frame_bytes;
  std::atomic<bool> stopping{false};
  std::mutex mutex;
  std::vector<std::weak_ptr<WsSession>> sessions;
};

// One websocket connection. Everything runs on the connection's strand.
class WsSession : public std::enable_shared_from_this<WsSession> {
 public:
  WsSession(tcp::socket&& socket, Shared& shared) : ws_(std::move(socket)), shared_(shared) {}

  void start(http::request<http::string_body> request) {
    // As openpi's server (websockets' defaults): a ping after 20 s of silence, the connection
    // dropped after 40 s without anything from the peer; a client waiting for a reply or idle
    // between episodes answers the pings and stays.
    auto timeout = websocket::stream_base::timeout::suggested(beast::role_type::server);
    timeout.idle_timeout = std::chrono::seconds(40);
    timeout.keep_alive_pings = true;
    ws_.set_option(timeout);
    ws_.set_option(websocket::stream_base::decorator(
        [](websocket::response_type& r) { r.set(http::field::server, "fibertune"); }));
    ws_.read_message_max(0);  // the limit is enforced while reading, so its error can be sent first
    ws_.auto_fragment(false);
    ws_.async_accept(request, beast::bind_front_handler(&WsSession::on_accept, shared_from_this()));
  }

  // Ends the session once its request in flight is answered (server stop).
  void shut_down() {
    net::post(ws_.get_executor(), [self = shared_from_this()] {
      self->stopping_ = true;
      self->pending_.clear();
      self->close_when_idle();
    });
  }

 private:
  struct Outgoing {
    bool text = false;
    std::string data;
    std::optional<websocket::close_code> close_after;
  };

  void on_accept(beast::error_code ec) {
    if (ec) return;
    send({false, shared_.metadata, {}});
    read();
  }

  // One read is always pending, so control frames (pings, close) are handled while a request
  // is with the Handler.
  void read() {
    ws_.async_read_some(buffer_.prepare(kReadChunk),
                        beast::bind_front_handler(&WsSession::on_read, shared_from_this()));
  }

  void on_read(beast::error_code ec, size_t bytes) {
    if (ec) return;  // closed by the peer, or after our close
    buffer_.commit(bytes);
    if (closing_) {
      buffer_.clear();
      return read();
    }
    if (ws_.got_text()) {
      fail_session("serve: expected binary msgpack frames, got a text frame");
      return read();
    }
    if (message_.size() + buffer_.size() > shared_.max_frame_bytes) {
      fail_session("serve: a frame is over the size limit of " + std::to_string(shared_.max_frame_bytes) +
                   " bytes (fibertune serve --max-frame-bytes)");
      return read();
    }
    const auto data = buffer_.data();
    message_.append(static_cast<const char*>(data.data()), data.size());
    buffer_.clear();
    if (ws_.is_message_done()) {
      if (pending_.size() >= kMaxQueuedFrames) {
        fail_session("serve: more than " + std::to_string(kMaxQueuedFrames) +
                     " frames sent ahead of their replies (the protocol is one request, then its reply)");
        return read();
      }
      pending_.push_back({std::move(message_), Clock::now()});
      message_.clear();
      dispatch();
    }
    read();
  }

  void dispatch() {
    if (busy_ || pending_.empty() || closing_) return;
    busy_ = true;
    auto [frame, arrived] = std::move(pending_.front());
    pending_.pop_front();
    arrived_ = arrived;
    auto self = shared_from_this();
    // The guard keeps run() from returning while the Handler holds the request, so the server
    // (and its io_context) outlives every reply's post.
    auto work = net::make_work_guard(ws_.get_executor());
    shared_.handler.handle({std::move(frame), prev_total_ms_}, [self, work = std::move(work)](Response r) mutable {
      // The Handler's thread lets go of everything tied to the io_context while the guard still
      // keeps run() going: first the session (the posted reply holds the only reference), then
      // the guard with its executor. Otherwise a session or strand could end on this thread
      // after run() has returned and the io_context is gone.
      {
        auto session = std::move(self);
        auto executor = session->ws_.get_executor();
        net::post(executor,
                  [session = std::move(session), r = std::move(r)]() mutable { session->on_response(std::move(r)); });
      }
      { auto guard = std::move(work); }
    });
  }

  void on_response(Response r) {
    busy_ = false;
    if (!r.error.empty()) return fail_session(r.error);
    if (closing_) return;
    // Taken as the reply is handed to the socket (openpi: after `await websocket.send`), so it is
    // set before the client can read the reply and send its next request.
    prev_total_ms_ = std::chrono::duration<double, std::milli>(Clock::now() - arrived_).count();
    send({false, std::move(r.frame), {}});
  }

  void fail_session(std::string message) {
    if (closing_) return;
    closing_ = true;
    pending_.clear();
    send({true, std::move(message), websocket::close_code::internal_error});
  }

  void close_when_idle() {
    if (!busy_ && !closing_ && outbox_.empty()) {
      closing_ = true;
      ws_.async_close(websocket::close_code::going_away, [self = shared_from_this()](beast::error_code) {});
    }
  }

  void send(Outgoing o) {
    outbox_.push_back(std::move(o));
    if (outbox_.size() == 1) write();
  }

  void write() {
    ws_.text(outbox_.front().text);
    ws_.async_write(net::buffer(outbox_.front().data),
                    beast::bind_front_handler(&WsSession::on_write, shared_from_this()));
  }

  void on_write(beast::error_code ec, size_t) {
    if (ec) return;
    Outgoing done = std::move(outbox_.front());
    outbox_.pop_front();
    if (done.close_after) {
      ws_.async_close(websocket::close_reason(*done.close_after, kErrorReason),
                      [self = shared_from_this()](beast::error_code) {});
      return;
    }
    if (!outbox_.empty()) return write();
    dispatch();
    if (stopping_) close_when_idle();
  }

  websocket::stream<beast::tcp_stream> ws_;
  Shared& shared_;
  beast::flat_buffer buffer_;
  std::string message_;  // the frame being received
  std::deque<std::pair<std::string, Clock::time_point>> pending_;
  std::deque<Outgoing> outbox_;
  Clock::time_point arrived_;
  std::optional<double> prev_total_ms_;
  bool busy_ = false;  // a request is with the Handler
  bool closing_ = false;
  bool stopping_ = false;
};

// A connection before its upgrade: /healthz, or a websocket handshake.
class HttpSession : public std::enable_shared_from_this<HttpSession> {
 public:
  HttpSession(tcp::socket&& socket, Shared& shared) : stream_(std::move(socket)), shared_(shared) {}

  void start() {
    parser_.emplace();
    parser_->header_limit(16 * 1024);
    parser_->body_limit(16 * 1024);
    stream_.expires_after(std::chrono::seconds(30));
    http::async_read(stream_, buffer_, *parser_, beast::bind_front_handler(&HttpSession::on_read, shared_from_this()));
  }

 private:
  void on_read(beast::error_code ec, size_t) {
    if (ec) return;
    auto request = parser_->release();
    if (websocket::is_upgrade(request)) {
      // Registered under the lock stop() takes, so a session either is shut down by stop() or
      // never starts.
      std::unique_lock lock(shared_.mutex);
      if (!shared_.stopping) {
        stream_.expires_never();
        auto session = std::make_shared<WsSession>(stream_.release_socket(), shared_);
        std::erase_if(shared_.sessions, [](const auto& w) { return w.expired(); });
        shared_.sessions.push_back(session);
        lock.unlock();
        session->start(std::move(request));
        return;
      }
    }
    const bool health = request.method() == http::verb::get && request.target() == "/healthz";
    response_.version(request.version());
    response_.keep_alive(false);
    response_.set(http::field::server, "fibertune");
    response_.set(http::field::content_type, "text/plain");
    response_.result(health             ? http::status::ok
                     : shared_.stopping ? http::status::service_unavailable
                                        : http::status::upgrade_required);
    response_.body() = health ? "OK\n" : "expected a websocket upgrade, or GET /healthz\n";
    response_.prepare_payload();
    http::async_write(stream_, response_, [self = shared_from_this()](beast::error_code, size_t) {
      beast::error_code ignored;
      self->stream_.socket().shutdown(tcp::socket::shutdown_send, ignored);
    });
  }

  beast::tcp_stream stream_;
  Shared& shared_;
  beast::flat_buffer buffer_;
  std::optional<http::request_parser<http::string_body>> parser_;
  http::response<http::string_body> response_;
};

}  // namespace

// Handlers capture `this`: they run inside run(), and the io_context (destroyed last) drops any
// that never ran.
struct WebsocketServer::Impl {
  Impl(const ServerOptions& o, std::string metadata, Handler& handler)
      : options(o),
        shared(handler, std::move(metadata), o.max_frame_bytes),
        acceptor(net::make_strand(ioc)),
        signals(ioc) {}

  void accept() {
    acceptor.async_accept(net::make_strand(ioc), [this](beast::error_code ec, tcp::socket s) {
      if (ec) return;  // the acceptor was closed
      // Replies are single writes a client waits for: Nagle's delay would only add latency.
      s.set_option(tcp::no_delay(true), ec);
      std::make_shared<HttpSession>(std::move(s), shared)->start();
      accept();
    });
  }

  ServerOptions options;
  net::io_context ioc;
  Shared shared;
  tcp::acceptor acceptor;
  net::signal_set signals;
};

WebsocketServer::WebsocketServer(const ServerOptions& options, std::string metadata, Handler& handler)
    : impl_(std::make_unique<Impl>(options, std::move(metadata), handler)) {
  check(options.threads >= 1, "serve: --threads must be >= 1");
  check(options.max_frame_bytes >= 1, "serve: --max-frame-bytes must be >= 1");
  beast::error_code ec;
  const auto address = net::ip::make_address(options.host, ec);
  check(!ec, "serve: '", options.host, "' is not an IP address (", ec.message(), ")");
  const tcp::endpoint endpoint(address, options.port);
  auto& a = impl_->acceptor;
  a.open(endpoint.protocol(), ec);
  if (!ec) a.set_option(net::socket_base::reuse_address(true), ec);
  if (!ec) a.bind(endpoint, ec);
  if (!ec) a.listen(net::socket_base::max_listen_connections, ec);
  check(!ec, "serve: cannot listen on ", options.host, ":", options.port, " (", ec.message(), ")");
}

WebsocketServer::~WebsocketServer() { stop(); }

uint16_t WebsocketServer::port() const { return impl_->acceptor.local_endpoint().port(); }

void WebsocketServer::run() {
  impl_->accept();
  std::vector<std::thread> extra;
  for (int i = 1; i < impl_->options.threads; ++i) extra.emplace_back([this] { impl_->ioc.run(); });
  impl_->ioc.run();
  for (auto& t : extra) t.join();
}

void WebsocketServer::stop() {
  Impl* impl = impl_.get();
  std::lock_guard lock(impl->shared.mutex);
  if (impl->shared.stopping.exchange(true)) return;
  net::post(impl->acceptor.get_executor(), [impl] {
    beast::error_code ignored;
    impl->acceptor.close(ignored);
    impl->signals.cancel(ignored);
  });
  for (const auto& w : impl->shared.sessions)
    if (auto s = w.lock()) s->shut_down();
}

void WebsocketServer::stop_on_signals() {
  impl_->signals.add(SIGINT);
  impl_->signals.add(SIGTERM);
  impl_->signals.async_wait([this](beast::error_code ec, int signal) {
    if (ec) return;
    log_info("serve: signal ", signal, ", finishing the requests in flight");
    stop();
  });
}

}  // namespace fibertune::serve
