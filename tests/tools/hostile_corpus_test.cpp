// The hostile-input corpus (tests/fixtures/hostile/, written by make_corpus.py) through the CLI:
// each case runs in a child process under a 2 GiB address-space limit and a 60 s time limit and
// must exit 1 with one clear error line, no signal, no hang, and nothing written outside the
// output folder it was given. The table printed at the end (case, exit, peak RSS, wall time,
// error line) is the record of what each input now does; FIBERTUNE_HOSTILE_CLI=PATH runs the
// corpus against another build of the CLI (an older revision, to measure what it did).
#include <gtest/gtest.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "support/test_support.h"

namespace fibertune {
namespace {

namespace fs = std::filesystem;
using Json = nlohmann::json;

constexpr rlim_t kAddressSpace = rlim_t{2} << 30;
constexpr int kSeconds = 60;

const fs::path kFixtures = FIBERTUNE_TEST_DATA_DIR;
const fs::path kHostile = kFixtures / "hostile";

struct Outcome {
  bool exited = false;
  int code = -1;
  int signal = 0;
  bool timed_out = false;
  long peak_rss_kb = 0;
  double seconds = 0;
  std::string out, err;
};

// Runs the CLI with `args` in `cwd` under the limits; stdout and stderr go to files there.
Outcome run_limited(const std::vector<std::string>& args, const fs::path& cwd) {
  const fs::path out = cwd / "stdout.txt", err = cwd / "stderr.txt";
  const auto start = std::chrono::steady_clock::now();
  const pid_t pid = ::fork();
  if (pid == 0) {
    const rlimit as{kAddressSpace, kAddressSpace}, cpu{kSeconds, kSeconds + 5};
    ::setrlimit(RLIMIT_AS, &as);
    ::setrlimit(RLIMIT_CPU, &cpu);
    if (::chdir(cwd.c_str()) != 0 || !std::freopen(out.c_str(), "w", stdout) || !std::freopen(err.c_str(), "w", stderr))
      ::_exit(127);
    std::vector<char*> argv;
    const char* other = std::getenv("FIBERTUNE_HOSTILE_CLI");
    static std::string cli = other ? other : FIBERTUNE_CLI_PATH;
    argv.push_back(cli.data());
    for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    ::execv(cli.c_str(), argv.data());
    ::_exit(127);
  }
  Outcome o;
  int status = 0;
  rusage usage{};
  while (::wait4(pid, &status, WNOHANG, &usage) == 0) {
    if (std::chrono::steady_clock::now() - start > std::chrono::seconds(kSeconds)) {
      o.timed_out = true;  // a FIFO or a loop: the process would hang
      ::kill(pid, SIGKILL);
      ::wait4(pid, &status, 0, &usage);
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  o.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  o.exited = WIFEXITED(status);
  o.code = o.exited ? WEXITSTATUS(status) : -1;
  o.signal = WIFSIGNALED(status) ? WTERMSIG(status) : 0;
  o.peak_rss_kb = usage.ru_maxrss;
  o.out = testing::read_bytes(out);
  o.err = testing::read_bytes(err);
  return o;
}

// Every file and link under `root` (except `skip`) with its size and modification time; folders
// by name only (their times change when the harness writes its own files beside a case).
std::map<std::string, std::string> snapshot(const fs::path& root, const fs::path& skip) {
  std::map<std::string, std::string> entries;
  for (auto it = fs::recursive_directory_iterator(root); it != fs::recursive_directory_iterator(); ++it) {
    if (it->path() == skip) {
      it.disable_recursion_pending();
      continue;
    }
    struct stat st {};
    ::lstat(it->path().c_str(), &st);
    entries[it->path().lexically_relative(root).string()] =
        S_ISDIR(st.st_mode) ? "folder"
                            : std::to_string(st.st_size) + " bytes @" + std::to_string(st.st_mtim.tv_sec) + "." +
                                  std::to_string(st.st_mtim.tv_nsec);
  }
  return entries;
}

// What differs between two snapshots, one line per entry.
std::string differences(const std::map<std::string, std::string>& before,
                        const std::map<std::string, std::string>& after) {
  std::string out;
  for (const auto& [path, what] : after) {
    const auto it = before.find(path);
    if (it == before.end())
      out += "  written: " + path + "\n";
    else if (it->second != what)
      out += "  changed: " + path + "\n";
  }
  for (const auto& [path, what] : before)
    if (!after.count(path)) out += "  deleted: " + path + "\n";
  return out;
}

// Lays `from` over `to`: files and links replace what is there (symbolic links stay links).
void overlay(const fs::path& from, const fs::path& to) {
  for (const auto& e : fs::recursive_directory_iterator(from)) {
    const fs::path target = to / e.path().lexically_relative(from);  // relative() would follow links
    if (e.is_directory() && !e.is_symlink()) {
      fs::create_directories(target);
      continue;
    }
    fs::remove(target);
    if (e.is_symlink())
      fs::copy_symlink(e.path(), target);
    else
      fs::copy_file(e.path(), target);
  }
}

std::vector<std::string> lines_of(const std::string& text) {
  std::vector<std::string> lines;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);) lines.push_back(line);
  return lines;
}

class HostileCorpus : public testing::TempDirTest {
 protected:
  // The base of a case: a fixture folder, the v2.1 fixture converted to v3.0 by the CLI, or none.
  void lay_base(const std::string& base, const fs::path& in) {
    const auto copy = [&](const fs::path& from) { fs::copy(from, in, fs::copy_options::recursive); };
    if (base == "v21")
      copy(kFixtures / "lerobot" / "v21");
    else if (base == "calvin")
      copy(kFixtures / "sources" / "calvin");
    else if (base == "v3")
      copy(v3_base());
    else
      ASSERT_EQ(base, "none");
  }

  fs::path v3_base() {
    const fs::path v3 = dir_ / "v3_base";
    if (fs::exists(v3)) return v3;
    const auto o = run_limited({"--threads", "1", "dataset", "convert", "--from", "lerobot-v2.1",
                                (kFixtures / "lerobot" / "v21").string(), "--out", v3.string()},
                               dir_);
    EXPECT_EQ(o.code, 0) << o.err;
    return v3;
  }
};

TEST_F(HostileCorpus, EveryCaseExitsWithOneLineAndWritesNothingOutside) {
  const Json cases = Json::parse(testing::read_bytes(kHostile / "cases.json"));
  ASSERT_GE(cases.size(), 30u);
  std::ostringstream table;
  long worst_rss = 0;
  std::string worst;
  for (const auto& c : cases) {
    const std::string name = c["name"];
    SCOPED_TRACE(name);
    // ROOT/<case>/{in, out}, and ROOT/secret.parquet for links that try to reach it.
    const fs::path root = dir_ / "cases" / name, in = root / "in", out = root / "out";
    fs::create_directories(root);
    testing::write_bytes(root / "secret.parquet", "not the dataset's");
    lay_base(c["base"], in);
    fs::create_directories(in);
    if (fs::exists(kHostile / "cases" / name)) overlay(kHostile / "cases" / name, in);  // FIFO-only cases have none
    for (const auto& fifo : c.value("fifo", Json::array())) {
      const fs::path path = in / fifo.get<std::string>();
      fs::remove(path);
      ASSERT_EQ(::mkfifo(path.c_str(), 0600), 0) << path;
    }
    std::vector<std::string> args = {"--threads", "1"};
    for (const auto& a : c["command"]) {
      std::string arg = a;
      for (const auto& [key, value] : {std::pair{"{in}", in.string()}, std::pair{"{out}", out.string()}})
        if (const auto at = arg.find(key); at != std::string::npos) arg.replace(at, std::string(key).size(), value);
      args.push_back(arg);
    }
    const auto before = snapshot(dir_ / "cases", out);
    const Outcome o = run_limited(args, root);

    EXPECT_FALSE(o.timed_out) << "hung";
    EXPECT_TRUE(o.exited) << "killed by signal " << o.signal;
    EXPECT_EQ(o.code, 1) << o.err;
    // One error line, last; anything before it is a log line. `dataset verify` lists the
    // problems it found on stdout and ends with their count.
    const auto lines = lines_of(o.err);
    EXPECT_FALSE(lines.empty());
    const std::string error = lines.empty() ? "" : lines.back();
    EXPECT_EQ(error.rfind("fibertune: error: ", 0), 0u) << o.err;
    const std::string expect = c["expect"];
    EXPECT_TRUE(error.find(expect) != std::string::npos || o.out.find(expect) != std::string::npos)
        << "'" << expect << "' in neither " << error << " nor " << o.out;
    for (size_t i = 0; i + 1 < lines.size(); ++i) EXPECT_TRUE(lines[i].starts_with('[')) << lines[i];
    // Nothing outside `out` changed but the harness's own stdout.txt and stderr.txt.
    auto after = snapshot(dir_ / "cases", out);
    for (const char* own : {"stdout.txt", "stderr.txt"}) after.erase((fs::path(name) / own).string());
    EXPECT_EQ(differences(before, after), "");
    EXPECT_FALSE(fs::exists(fs::path(out.string() + ".partial")));

    const std::string ended = o.timed_out ? "hung"
                              : !o.exited ? "signal " + std::to_string(o.signal)
                                          : "exit " + std::to_string(o.code);
    table << name << "\t" << ended << "\t" << o.peak_rss_kb / 1024 << " MB\t" << o.seconds << " s\t" << error << "\n";
    if (o.peak_rss_kb > worst_rss) worst_rss = o.peak_rss_kb, worst = name;
  }
  fmt::print("case\tended\tpeak RSS\twall\terror\n{}worst peak RSS: {} MB ({})\n", table.str(), worst_rss / 1024,
             worst);
}

}  // namespace
}  // namespace fibertune
