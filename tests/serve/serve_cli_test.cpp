// `fibertune serve` and `fibertune eval --server` end to end, on the shipped base policy:
//   - `eval --server` against `serve` gives the same per-trial outcomes (first contact, lift and
//     success steps) as `eval --checkpoint` on the same checkpoint and seeds;
//   - the server answers /healthz, and exits 0 on SIGTERM;
//   - an independent peer (tests/fixtures/serve/openpi_peer.py: Debian's python3-websockets and
//     python3-msgpack, written from openpi's protocol) reads our server's replies and errors,
//     and `eval --server` runs against its minimal openpi-style server;
//   - bad invocations fail in one line.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

#include <nlohmann/json.hpp>

#include "core/assets.h"
#include "serve/websocket_client.h"

namespace fibertune::serve {
namespace {

// A `fibertune serve` child whose first stdout line names its port.
class ServeProcess {
 public:
  explicit ServeProcess(const std::string& checkpoint, const std::string& obs_map = "lerobot") {
    int out[2];
    EXPECT_EQ(::pipe(out), 0);
    pid_ = ::fork();
    if (pid_ == 0) {
      ::dup2(out[1], STDOUT_FILENO);
      ::close(out[0]);
      ::execl(FIBERTUNE_CLI_PATH, FIBERTUNE_CLI_PATH, "--threads", "1", "serve", "--checkpoint", checkpoint.c_str(),
              "--port", "0", "--obs-map", obs_map.c_str(), static_cast<char*>(nullptr));
      ::_exit(127);
    }
    ::close(out[1]);
    stdout_ = ::fdopen(out[0], "r");
    std::array<char, 4096> line{};
    if (std::fgets(line.data(), line.size(), stdout_) != nullptr) first_line_ = line.data();
    const auto at = first_line_.find("ws://127.0.0.1:");
    if (at != std::string::npos) port_ = std::stoi(first_line_.substr(at + 15));
  }
  ~ServeProcess() {
    if (pid_ > 0 && !reaped_) {
      ::kill(pid_, SIGKILL);
      ::waitpid(pid_, nullptr, 0);
    }
    if (stdout_) std::fclose(stdout_);
  }
  int port() const { return port_; }
  const std::string& first_line() const { return first_line_; }
  // SIGTERM, then the exit status.
  int terminate() {
    ::kill(pid_, SIGTERM);
    int status = 0;
    ::waitpid(pid_, &status, 0);
    reaped_ = true;
    return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  }

 private:
  pid_t pid_ = -1;
  FILE* stdout_ = nullptr;
  std::string first_line_;
  int port_ = 0;
  bool reaped_ = false;
};

// stdout of the shell command `command`, and its exit status.
std::pair<std::string, int> run_command(const std::string& command) {
  FILE* pipe = ::popen(command.c_str(), "r");
  std::string out;
  std::array<char, 4096> buffer{};
  while (std::fgets(buffer.data(), buffer.size(), pipe) != nullptr) out += buffer.data();
  const int status = ::pclose(pipe);
  return {out, WIFEXITED(status) ? WEXITSTATUS(status) : -1};
}

// stdout of `fibertune <args>` (with stderr when `with_stderr`), and its exit status.
std::pair<std::string, int> run_cli(const std::string& args, bool with_stderr = false) {
  return run_command(std::string(FIBERTUNE_CLI_PATH) + " " + args + (with_stderr ? " 2>&1" : " 2>/dev/null"));
}

TEST(ServeCli, EvalOverTheServerMatchesEvalInProcess) {
  const std::string base = asset_path("pi05_mini_sim_base/config.json").parent_path().string();
  ServeProcess server(base);
  ASSERT_GT(server.port(), 0) << "first line: " << server.first_line();
  EXPECT_EQ(http_get("127.0.0.1", static_cast<uint16_t>(server.port()), "/healthz").second, "OK\n");

  const std::string trials = " --trials-per-color 1 --colors yellow,green --seed 5 --json";
  const auto [local, local_rc] = run_cli("--threads 1 eval --checkpoint " + base + trials);
  const auto [remote, remote_rc] =
      run_cli("--threads 1 eval --server ws://127.0.0.1:" + std::to_string(server.port()) + trials);
  ASSERT_EQ(local_rc, 0) << local;
  ASSERT_EQ(remote_rc, 0) << remote;
  const auto l = nlohmann::json::parse(local), r = nlohmann::json::parse(remote);
  ASSERT_EQ(l["trials"].size(), 2u);
  ASSERT_EQ(r["trials"].size(), 2u);
  for (size_t i = 0; i < 2; ++i) {
    EXPECT_EQ(l["trials"][i]["seed"], r["trials"][i]["seed"]);
    EXPECT_EQ(l["trials"][i]["steps"], r["trials"][i]["steps"]) << "trial " << i;
    for (const char* k : {"first_contact_step", "first_lift_step", "first_success_step", "failure"})
      EXPECT_EQ(l["trials"][i][k], r["trials"][i][k]) << "trial " << i << ": " << k;
  }
  EXPECT_EQ(r["provenance"]["config"]["policy"], "server");
  EXPECT_EQ(server.terminate(), 0);
}

// Debian's python3 with the packages the peer imports, or the reason it cannot run.
std::string peer_unavailable() {
  if (std::system("/usr/bin/python3 -c 'import websockets, msgpack, numpy' >/dev/null 2>&1") == 0) return {};
  return "/usr/bin/python3 with websockets, msgpack and numpy is missing (Debian: python3-websockets "
         "python3-msgpack python3-numpy; scripts/setup.sh installs them)";
}
const std::string kPeer = std::string(FIBERTUNE_TEST_DATA_DIR) + "/serve/openpi_peer.py";

TEST(ServeCli, AnIndependentOpenpiClientReadsOurReplies) {
  if (const auto why = peer_unavailable(); !why.empty()) GTEST_SKIP() << why;
  ServeProcess server(asset_path("pi05_mini_sim_base/config.json").parent_path().string(), "libero");
  ASSERT_GT(server.port(), 0) << "first line: " << server.first_line();
  const auto [out, rc] =
      run_command("/usr/bin/python3 " + kPeer + " client ws://127.0.0.1:" + std::to_string(server.port()));
  ASSERT_EQ(rc, 0) << out;
  const auto j = nlohmann::json::parse(out);
  EXPECT_EQ(j["metadata"]["policy"], "pi05-mini");
  EXPECT_EQ(j["actions_shape"], nlohmann::json::array({50, 6}));
  EXPECT_EQ(j["actions_dtype"], "<f4");
  EXPECT_TRUE(j["actions_finite"].get<bool>());
  EXPECT_EQ(j["first_server_timing"], nlohmann::json::array({"infer_ms"}));
  EXPECT_EQ(j["server_timing"], nlohmann::json::array({"infer_ms", "prev_total_ms"}));
  EXPECT_EQ(j["policy_timing"], nlohmann::json::array({"infer_ms"}));
  EXPECT_TRUE(j["error_is_text"].get<bool>());
  EXPECT_NE(j["error"].get<std::string>().find("'observation/state' has 7 values, the policy takes 6"),
            std::string::npos);
  EXPECT_EQ(j["close_code"], 1011);
  EXPECT_EQ(server.terminate(), 0);
}

TEST(ServeCli, EvalRunsAgainstAMinimalOpenpiServer) {
  if (const auto why = peer_unavailable(); !why.empty()) GTEST_SKIP() << why;
  const auto dir = std::filesystem::temp_directory_path() / ("fibertune_peer_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const auto port_file = (dir / "port").string();
  const pid_t peer = ::fork();
  if (peer == 0) {
    ::execl("/usr/bin/python3", "/usr/bin/python3", kPeer.c_str(), "server", port_file.c_str(),
            static_cast<char*>(nullptr));
    ::_exit(127);
  }
  std::string port;
  for (int i = 0; i < 200 && port.empty(); ++i) {
    std::ifstream in(port_file);
    std::getline(in, port);
    if (port.empty()) ::usleep(50'000);
  }
  ASSERT_FALSE(port.empty()) << "the peer server wrote no port";
  const auto [out, rc] = run_cli("--threads 1 eval --server ws://127.0.0.1:" + port +
                                 " --trials-per-color 1 --colors yellow --replan-steps 5 --json");
  ::kill(peer, SIGTERM);
  ::waitpid(peer, nullptr, 0);
  std::filesystem::remove_all(dir);
  ASSERT_EQ(rc, 0) << out;
  const auto j = nlohmann::json::parse(out);
  ASSERT_EQ(j["trials"].size(), 1u);
  // The peer's actions hold the arm where it is: the episode runs to its time limit untouched.
  const int64_t steps = j["trials"][0]["steps"];
  EXPECT_EQ(j["trials"][0]["first_contact_step"], -1);
  EXPECT_EQ(j["timing"]["policy"]["queries"], (steps + 4) / 5);
}

TEST(ServeCli, RefusesBadInvocationsInOneLine) {
  const std::pair<const char*, const char*> cases[] = {
      {"serve", "--checkpoint DIR is required"},
      {"eval --server http://x:1", "not a ws://HOST:PORT address"},
      {"eval --server ws://127.0.0.1:1 --checkpoint x", "mutually exclusive"},
      {"eval --server ws://127.0.0.1:1", "cannot connect to ws://127.0.0.1:1"},
  };
  for (const auto& [args, expected] : cases) {
    const auto [out, rc] = run_cli(args, true);
    EXPECT_NE(rc, 0) << args;
    EXPECT_NE(out.find(expected), std::string::npos) << args << ": " << out;
  }
}

}  // namespace
}  // namespace fibertune::serve
