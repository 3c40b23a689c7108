#include "demo_stages.h"

#include <fcntl.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iostream>
#include <map>

#include <fmt/format.h>

#include "core/error.h"
#include "core/json_file.h"
#include "train/train_config.h"

namespace fibertune::cli::demo {

double seconds_since(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

std::function<void(int64_t, int64_t)> progress_line(const std::string& what) {
  return [what, tty = ::isatty(STDERR_FILENO) == 1](int64_t done, int64_t total) {
    if (!tty && done != total) return;
    fmt::print(stderr, "{}demo: {} {}/{}{}", tty ? "\r" : "", what, static_cast<long long>(done),
               static_cast<long long>(total), done == total ? "\n" : "");
  };
}

const std::vector<std::string>& palette_names() {
  static const std::vector<std::string> names = [] {
    std::vector<std::string> out;
    for (const auto& c : sim::default_palette()) out.push_back(c.name);
    return out;
  }();
  return names;
}

std::vector<std::string> execution_args() {
  return {"--replan-steps", std::to_string(kReplanSteps), "--temporal-ensemble",
          fmt::format("{:g}", kTemporalEnsemble)};
}

std::string comma_joined(const std::vector<std::string>& items) {
  std::string s;
  for (const auto& item : items) s += (s.empty() ? "" : ",") + item;
  return s;
}

nlohmann::json read_json_or_empty(const std::filesystem::path& path) {
  if (!std::filesystem::exists(path)) return nlohmann::json::object();
  return read_json_file(path);
}

void record_stage(sim::RecordOptions o) {
  if (std::filesystem::exists(o.out / "meta" / "info.json")) {
    std::cout << "demo: reusing the demonstrations in " << o.out.string() << "\n";
    return;
  }
  o.progress = progress_line("recording episode");
  const auto start = std::chrono::steady_clock::now();
  const auto s = sim::record_demonstrations(o);
  fmt::print("demo: recorded {} episodes ({} frames, {} failed expert attempts re-drawn) in {:.0f} s\n",
             static_cast<long long>(s.episodes), static_cast<long long>(s.frames),
             static_cast<long long>(s.failed_attempts), seconds_since(start));
}

TrainResult train_stage(const std::filesystem::path& config, const std::vector<std::string>& overrides,
                        const std::string& label) {
  std::vector<ConfigSource> sources = {{ConfigSource::Kind::kFile, config.string()}};
  for (const auto& s : overrides) sources.push_back({ConfigSource::Kind::kOverride, s});
  TrainOptions options;
  resolve_train_options(sources, options);
  std::cout << "demo: training " << label << " (" << options.steps << " steps of " << options.data.loader.batch_size
            << " x " << options.grad_accum << " samples)\n";
  const auto start = std::chrono::steady_clock::now();
  auto result = train(options);
  fmt::print("demo: {} at step {} ({} trained in this call, {:.0f} s)\n", label,
             static_cast<long long>(result.steps_done), static_cast<long long>(result.steps_done - result.resumed_from),
             seconds_since(start));
  return result;
}

namespace {

// Starts `fibertune ARGS...` (the executable at `self`) with stdout and stderr appended to its log.
pid_t spawn(const std::string& self, const Child& c) {
  std::vector<std::string> argv = {self};
  argv.insert(argv.end(), c.args.begin(), c.args.end());
  std::vector<char*> raw;
  for (auto& a : argv) raw.push_back(a.data());
  raw.push_back(nullptr);
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_addopen(&actions, STDOUT_FILENO, c.log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
  posix_spawn_file_actions_adddup2(&actions, STDOUT_FILENO, STDERR_FILENO);
  pid_t pid = 0;
  const int rc = ::posix_spawn(&pid, self.c_str(), &actions, nullptr, raw.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  check(rc == 0, "demo: cannot start ", c.label, ": ", std::strerror(rc));
  return pid;
}

}  // namespace

void run_parallel(const std::vector<Child>& children, int max_running, const std::string& command) {
  std::vector<char> self(4096, '\0');
  const ssize_t n = ::readlink("/proc/self/exe", self.data(), self.size() - 1);
  check(n > 0, "demo: cannot find this executable (/proc/self/exe)");
  const size_t limit = max_running > 0 ? static_cast<size_t>(max_running) : children.size();
  const auto start = std::chrono::steady_clock::now();
  std::map<pid_t, size_t> running;
  size_t next = 0, finished = 0;
  std::string failed;
  while (finished < children.size()) {
    // A failure stops new starts; the running children are still waited for.
    while (failed.empty() && next < children.size() && running.size() < limit) {
      running[spawn(self.data(), children[next])] = next;
      ++next;
    }
    if (running.empty()) break;
    int status = 0;
    const pid_t pid = ::waitpid(-1, &status, 0);
    if (pid < 0) {
      check(errno == EINTR, "demo: waitpid failed: ", std::strerror(errno));
      continue;
    }
    const auto it = running.find(pid);
    if (it == running.end()) continue;
    const auto& c = children[it->second];
    running.erase(it);
    ++finished;
    const bool ok = WIFEXITED(status) && WEXITSTATUS(status) == 0;
    fmt::print("{}: {} {} after {:.0f} s ({}/{}; log: {})\n", command, c.label, ok ? "finished" : "FAILED",
               seconds_since(start), finished, children.size(), c.log.string());
    if (!ok && failed.empty()) failed = c.label + " failed; see " + c.log.string();
  }
  check(failed.empty(), command, ": ", failed);
}

}  // namespace fibertune::cli::demo
