// openpi's remote-policy protocol (src/serve), torch-free: msgpack-numpy against bytes Python's
// msgpack writes, the observation maps, and the websocket server with test policies behind the
// batcher: /healthz, the metadata frame, one test per malformed input (each answered with a
// text frame and close 1011 while other connections go on), 8 clients x 200 requests, pings
// during a slow inference, batching across clients and a stop that finishes what is in flight.
#include <fmt/format.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstring>
#include <future>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "serve/batcher.h"
#include "serve/msgpack_numpy.h"
#include "serve/obs_map.h"
#include "serve/policy_service.h"
#include "serve/websocket_client.h"
#include "serve/websocket_server.h"
#include "support/test_support.h"

namespace fibertune::serve {
namespace {

using fibertune::testing::error_of;
using namespace std::chrono_literals;

std::string from_hex(std::string_view hex) {
  std::string out;
  for (size_t i = 0; i + 1 < hex.size(); i += 2)
    out.push_back(static_cast<char>(std::stoi(std::string(hex.substr(i, 2)), nullptr, 16)));
  return out;
}

// Python 3.11, msgpack 1.0.3, numpy 1.24, with openpi's pack_array as `default`:
//   msgpack.packb({"observation/state": np.array([0.5, -1.0]),
//                  "observation/image": np.arange(12, dtype=np.uint8).reshape(2, 2, 3),
//                  "prompt": "pick", "step": np.int64(7)}, default=pack_array)
constexpr std::string_view kPythonObservation =
    "84b16f62736572766174696f6e2f737461746584c40b5f5f6e6461727261795f5fc3c40464617461c410000000000000e03f0000"
    "00000000f0bfc4056474797065a33c6638c40573686170659102b16f62736572766174696f6e2f696d61676584c40b5f5f6e646172"
    "7261795f5fc3c40464617461c40c000102030405060708090a0bc4056474797065a37c7531c405736861706593020203a670726f6d"
    "7074a47069636ba47374657083c40d5f5f6e7067656e657269635f5fc3c4046461746107c4056474797065a33c6938";
//   msgpack.packb({"actions": np.array([[1.5, -2.0]], dtype=np.float32)}, default=pack_array)
constexpr std::string_view kPythonActions =
    "81a7616374696f6e7384c40b5f5f6e6461727261795f5fc3c40464617461c4080000c03f000000c0c4056474797065a33c6634c405"
    "7368617065920102";

TEST(MsgpackNumpy, DecodesWhatPythonPacks) {
  const Message m = decode_message(from_hex(kPythonObservation));
  ASSERT_EQ(m.size(), 4u);
  const auto& state = std::get<NdArray>(m.at("observation/state"));
  EXPECT_EQ(state.dtype, "<f8");
  EXPECT_EQ(to_floats(state, "s"), (std::vector<float>{0.5f, -1.0f}));
  const auto& image = std::get<NdArray>(m.at("observation/image"));
  EXPECT_EQ(image.shape, (std::vector<int64_t>{2, 2, 3}));
  EXPECT_EQ(image.data[11], 11);
  EXPECT_EQ(std::get<std::string>(m.at("prompt")), "pick");
  EXPECT_EQ(std::get<int64_t>(m.at("step")), 7);  // an np.generic scalar
}

TEST(MsgpackNumpy, PacksArraysAsPythonDoes) {
  const float actions[] = {1.5f, -2.0f};
  Packer p;
  p.map(1).key("actions").array(float32_array({1, 2}, actions));
  EXPECT_EQ(p.bytes(), from_hex(kPythonActions));
}

TEST(MsgpackNumpy, RoundTripsAndFlattensNestedMaps) {
  Packer p;
  p.map(2).key("images").map(1).key("cam_high").array({"|u1", {1, 1, 3}, "abc"});
  p.key("state").value(Value{2.5});
  const Message m = decode_message(p.bytes());
  EXPECT_EQ(std::get<NdArray>(m.at("images/cam_high")).data, "abc");
  EXPECT_EQ(std::get<double>(m.at("state")), 2.5);
  Message flat = {{"a", int64_t{-3}}, {"b", true}, {"c", std::string("x")}, {"d", std::monostate{}}};
  EXPECT_EQ(decode_message(encode_message(flat)), flat);
}

TEST(MsgpackNumpy, RefusesMalformedFramesInOneLine) {
  EXPECT_NE(error_of([] { decode_message("\xc1"); }).find("not valid msgpack"), std::string::npos);
  EXPECT_NE(error_of([] { decode_message("\x92\x01\x02"); }).find("not a msgpack map"), std::string::npos);
  EXPECT_NE(error_of([] { decode_message(std::string("\x80\x80", 2)); }).find("after its message"), std::string::npos);
  Packer short_data;
  short_data.map(1).key("x").array({"<f4", {2}, "1234"});
  EXPECT_NE(
      error_of([&] { decode_message(short_data.bytes()); }).find("'x': data has 4 bytes, shape [2] of <f4 needs 8"),
      std::string::npos);
  Packer complex_dtype;
  complex_dtype.map(1).key("x").array({"<c8", {1}, "12345678"});
  EXPECT_NE(error_of([&] { decode_message(complex_dtype.bytes()); }).find("dtype '<c8'"), std::string::npos);
  std::string deep;
  for (int i = 0; i < 40; ++i) deep += "\x81\xa1k";
  deep += "\x01";
  EXPECT_NE(error_of([&] { decode_message(deep); }).find("not valid msgpack"), std::string::npos);
}

TEST(ObsMap, MapsLiberoKeysToTheCameraSlots) {
  const ObsMap map = obs_map("libero", {});
  eval::Observation obs;
  obs.task = "put the bowl on the plate";
  obs.state = {1, 2, 3};
  obs.images["front"] = {2, 1, {1, 2, 3, 4, 5, 6}};
  obs.images["wrist"] = {1, 1, {7, 8, 9}};
  const Message m = observation_message(obs, map, {"front", "wrist"}, uint64_t{0xfedcba9876543210});
  EXPECT_TRUE(m.contains("observation/image") && m.contains("observation/wrist_image"));
  const PolicyQuery q = policy_query(decode_message(encode_message(m)), map, {{"a", "b"}, 3});
  EXPECT_EQ(q.obs.task, obs.task);
  EXPECT_EQ(q.obs.state, obs.state);
  EXPECT_EQ(q.obs.images.at("a").rgb, obs.images["front"].rgb);
  EXPECT_EQ(q.obs.images.at("b").width, 1);
  EXPECT_EQ(q.sample_seed, uint64_t{0xfedcba9876543210});
}

TEST(ObsMap, ReadsFloatChwImagesAsOpenpiDoes) {
  const float chw[] = {0.0f, 1.0f, 0.5f, 0.25f, 0.1f, 2.0f};  // [3, 1, 2]
  NdArray a = float32_array({3, 1, 2}, chw);
  const eval::Image image = image_of(a, "img");
  ASSERT_EQ(image.width, 2);
  ASSERT_EQ(image.height, 1);
  // pixel (0, 0) = (c0, c1, c2) at x 0; 255 * x truncated, clamped to [0, 255]
  EXPECT_EQ(image.rgb, (std::vector<uint8_t>{0, 127, 25, 255, 63, 255}));
  EXPECT_NE(error_of([] {
              image_of({"|u1", {4, 4, 4}, std::string(64, 0)}, "rgba");
            }).find("'rgba' has shape [4, 4, 4]"),
            std::string::npos);
}

TEST(ObsMap, NamesMissingKeysAndWrongWidths) {
  const ObsMap map = obs_map("lerobot", {"observation.images.front"});
  Message m = {{"task", std::string("t")}};
  EXPECT_NE(error_of([&] {
              policy_query(m, map, {{"front"}, 2});
            }).find("no 'observation.state' (it has task)"),
            std::string::npos);
  const float s[] = {1, 2, 3};
  m["observation.state"] = float32_array({3}, s);
  EXPECT_NE(error_of([&] {
              policy_query(m, map, {{"front"}, 2});
            }).find("has 3 values, the policy takes 2"),
            std::string::npos);
  EXPECT_NE(error_of([] { obs_map("nonsense", {}); }).find("unknown observation map 'nonsense'"), std::string::npos);
}

// ---- the server ------------------------------------------------------------------------------

// A [2, 1] chunk whose entries are the query's first state value and the batch size.
class EchoPolicy : public BatchPolicy {
 public:
  explicit EchoPolicy(std::chrono::milliseconds delay = 0ms) : delay_(delay) {}
  std::vector<PolicyReply> infer(const std::vector<const PolicyQuery*>& queries) override {
    std::this_thread::sleep_for(delay_);
    batches.fetch_add(1);
    std::vector<PolicyReply> out;
    for (const auto* q : queries) out.push_back({{q->obs.state[0], static_cast<float>(queries.size())}, 2, 1, 0.5, {}});
    return out;
  }
  std::atomic<int> batches{0};

 private:
  std::chrono::milliseconds delay_;
};

// A server on a free loopback port, its network loop on a thread of its own.
class ServerTest : public ::testing::Test {
 protected:
  void start(std::chrono::milliseconds delay = 0ms, BatcherOptions batching = {}, uint64_t max_frame = 1 << 20) {
    auto policy = std::make_unique<EchoPolicy>(delay);
    policy_ = policy.get();
    std::vector<std::unique_ptr<BatchPolicy>> policies;
    policies.push_back(std::move(policy));
    batcher_ = std::make_unique<Batcher>(std::move(policies), batching);
    service_ = std::make_unique<PolicyService>(map_, PolicyInputs{{"front"}, 1}, *batcher_);
    server_ = std::make_unique<WebsocketServer>(ServerOptions{"127.0.0.1", 0, max_frame, 2}, "\x80", *service_);
    loop_ = std::thread([this] { server_->run(); });
  }
  void TearDown() override {
    if (server_) server_->stop();
    if (loop_.joinable()) loop_.join();
  }
  std::string url() const { return "ws://127.0.0.1:" + std::to_string(server_->port()); }
  static std::string observation(float state) {
    eval::Observation obs;
    obs.task = "t";
    obs.state = {state};
    obs.images["front"] = {1, 1, {1, 2, 3}};
    return encode_message(
        observation_message(obs, obs_map("lerobot", {"observation.images.front"}), {"front"}, std::nullopt));
  }
  static float first_action(const std::string& reply) { return first_action(decode_message(reply)); }
  static float first_action(const Message& reply) {
    const NdArray a = reply_actions(reply);
    float v;
    std::memcpy(&v, a.data.data(), sizeof v);
    return v;
  }
  // The error text and close code the server answers `frame` with (text when `text`).
  std::pair<std::string, int> rejection(const std::string& frame, bool text = false) {
    WebsocketClient client(url());
    client.send(frame, text);
    const auto reply = client.receive();
    EXPECT_TRUE(reply.text);
    EXPECT_NE(error_of([&] { client.receive(); }).find("code 1011"), std::string::npos);
    return {reply.data, client.close_code()};
  }

  ObsMap map_ = obs_map("lerobot", {"observation.images.front"});
  EchoPolicy* policy_ = nullptr;
  std::unique_ptr<Batcher> batcher_;
  std::unique_ptr<PolicyService> service_;
  std::unique_ptr<WebsocketServer> server_;
  std::thread loop_;
};

TEST_F(ServerTest, AnswersHealthAndSendsMetadataFirst) {
  start();
  EXPECT_EQ(http_get("127.0.0.1", server_->port(), "/healthz"), (std::pair<int, std::string>{200, "OK\n"}));
  EXPECT_EQ(http_get("127.0.0.1", server_->port(), "/").first, 426);
  WebsocketClient client(url());
  EXPECT_EQ(client.metadata(), "\x80");
  const Message reply = decode_message(client.request(observation(4.0f)));
  EXPECT_EQ(first_action(reply), 4.0f);
  EXPECT_EQ(std::get<double>(reply.at("policy_timing/infer_ms")), 0.5);
  EXPECT_TRUE(reply.contains("server_timing/infer_ms"));
  EXPECT_FALSE(reply.contains("server_timing/prev_total_ms"));  // the first round has none
  const Message second = decode_message(client.request(observation(5.0f)));
  EXPECT_TRUE(second.contains("server_timing/prev_total_ms"));
}

TEST_F(ServerTest, EachMalformedInputGetsItsMessageAnd1011AndTheServerGoesOn) {
  start();
  WebsocketClient bystander(url());  // stays connected through every failure below
  const float wide[] = {1, 2};
  Packer wrong_width, wrong_dtype, short_data, missing, wrong_shape;
  wrong_width.map(3).key("task").text("t").key("observation.state").array(float32_array({2}, wide));
  wrong_width.key("observation.images.front").array({"|u1", {1, 1, 3}, "abc"});
  wrong_dtype.map(3).key("task").text("t").key("observation.state").array({"<c8", {1}, "12345678"});
  wrong_dtype.key("observation.images.front").array({"|u1", {1, 1, 3}, "abc"});
  short_data.map(1).key("observation.state").array({"<f4", {1}, "12"});
  missing.map(1).key("task").text("t");
  const float one[] = {1};
  wrong_shape.map(3).key("task").text("t").key("observation.state").array(float32_array({1}, one));
  wrong_shape.key("observation.images.front").array({"|u1", {2, 2, 4}, std::string(16, 0)});
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"\xc1 not msgpack", "not valid msgpack"},
      {missing.bytes(), "no 'observation.state'"},
      {wrong_dtype.bytes(), "dtype '<c8'"},
      {wrong_width.bytes(), "has 2 values, the policy takes 1"},
      {short_data.bytes(), "data has 2 bytes, shape [1] of <f4 needs 4"},
      {wrong_shape.bytes(), "has shape [2, 2, 4], expected an RGB image"},
      {std::string(2 << 20, 'x'), "over the size limit of 1048576 bytes"},
  };
  for (const auto& [frame, expected] : cases) {
    const auto [text, code] = rejection(frame);
    EXPECT_NE(text.find(expected), std::string::npos) << text;
    EXPECT_EQ(code, 1011);
  }
  const auto [text, code] = rejection("hello", /*text=*/true);
  EXPECT_NE(text.find("got a text frame"), std::string::npos) << text;
  EXPECT_EQ(first_action(bystander.request(observation(9.0f))), 9.0f);
  EXPECT_EQ(http_get("127.0.0.1", server_->port(), "/healthz").first, 200);
}

TEST_F(ServerTest, RefusesFramesSentFarAheadOfTheirReplies) {
  start(/*delay=*/300ms);  // the first request is still running while the others arrive
  WebsocketClient eager(url());
  for (int i = 0; i < 8; ++i) eager.send(observation(1.0f));
  std::string error;
  for (int i = 0; i < 8 && error.empty(); ++i) {
    const auto reply = eager.receive();
    if (reply.text) error = reply.data;
  }
  EXPECT_NE(error.find("frames sent ahead of their replies"), std::string::npos) << error;
  EXPECT_NE(error_of([&] { eager.receive(); }).find("code 1011"), std::string::npos);
}

TEST_F(ServerTest, EightClientsTwoHundredRequestsEach) {
  start();
  std::atomic<int> errors{0}, wrong{0};
  std::vector<std::thread> clients;
  std::vector<double> latencies_ms[8];
  for (int c = 0; c < 8; ++c)
    clients.emplace_back([&, c] {
      try {
        WebsocketClient client(url());
        for (int r = 0; r < 200; ++r) {
          const float v = static_cast<float>(c * 1000 + r);
          const auto start = std::chrono::steady_clock::now();
          if (first_action(client.request(observation(v))) != v) wrong.fetch_add(1);
          latencies_ms[c].push_back(
              std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count());
        }
      } catch (const std::exception& e) {
        errors.fetch_add(1);
        ADD_FAILURE() << e.what();
      }
    });
  for (auto& t : clients) t.join();
  EXPECT_EQ(errors.load(), 0);
  EXPECT_EQ(wrong.load(), 0);  // every reply answers its own request
  std::vector<double> all;
  for (const auto& l : latencies_ms) all.insert(all.end(), l.begin(), l.end());
  ASSERT_EQ(all.size(), 1600u);
  std::sort(all.begin(), all.end());
  fmt::print("8 clients x 200 requests: p50 {:.3f} ms, p99 {:.3f} ms\n", all[800], all[1584]);
}

TEST_F(ServerTest, PingsAndHealthAreAnsweredDuringASlowInference) {
  start(/*delay=*/1500ms);
  WebsocketClient client(url());
  client.send(observation(1.0f));
  std::this_thread::sleep_for(100ms);  // the inference is under way
  const auto health_start = std::chrono::steady_clock::now();
  EXPECT_EQ(http_get("127.0.0.1", server_->port(), "/healthz").first, 200);
  const double health_ms =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - health_start).count();
  const auto ping_sent = std::chrono::steady_clock::now();
  client.ping();
  const auto reply = client.receive();  // the pong arrives while this waits for the reply
  ASSERT_FALSE(reply.text) << reply.data;
  ASSERT_TRUE(client.last_pong().has_value());
  const double pong_ms = std::chrono::duration<double, std::milli>(*client.last_pong() - ping_sent).count();
  const double reply_ms =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - ping_sent).count();
  fmt::print("during a 1.5 s inference: pong after {:.2f} ms, /healthz in {:.2f} ms, reply after {:.0f} ms\n", pong_ms,
             health_ms, reply_ms);
  // A network loop blocked by the inference would answer both after >= 1.3 s.
  EXPECT_GT(reply_ms, 1000.0);
  EXPECT_LT(pong_ms, 700.0);
  EXPECT_LT(health_ms, 700.0);
}

TEST_F(ServerTest, BatchesQueriesOfSeveralClients) {
  start(/*delay=*/50ms, BatcherOptions{8, 200ms});
  std::vector<std::future<float>> replies;
  for (int c = 0; c < 4; ++c)
    replies.push_back(std::async(std::launch::async, [this, c] {
      WebsocketClient client(url());
      const Message m = decode_message(client.request(observation(static_cast<float>(c))));
      const NdArray a = reply_actions(m);
      float batch;
      std::memcpy(&batch, a.data.data() + sizeof(float), sizeof batch);
      return batch;
    }));
  float largest = 0;
  for (auto& r : replies) largest = std::max(largest, r.get());
  EXPECT_GT(largest, 1.0f);  // at least two clients' queries ran as one batch
  EXPECT_LT(policy_->batches.load(), 4);
}

TEST_F(ServerTest, StopFinishesTheRequestInFlight) {
  start(/*delay=*/300ms);
  WebsocketClient client(url());
  client.send(observation(3.0f));
  std::this_thread::sleep_for(50ms);
  server_->stop();
  const auto reply = client.receive();
  ASSERT_FALSE(reply.text) << reply.data;
  EXPECT_EQ(first_action(reply.data), 3.0f);
  EXPECT_NE(error_of([&] { client.receive(); }).find("code 1001"), std::string::npos);
  loop_.join();  // run() returned: every connection has ended
}

}  // namespace
}  // namespace fibertune::serve
