// Local multi-process launch (see launch.h): fork + execv per worker, worker output relayed
// line by line through pipes, SIGINT/SIGTERM forwarded, the rest stopped when one fails.
#include "train/launch.h"

#include "core/error.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <string>
#include <thread>
#include <vector>

extern char** environ;

namespace fibertune {

namespace {

// How long stopped workers get between SIGTERM (or a forwarded signal) and SIGKILL.
constexpr auto kStopGrace = std::chrono::seconds(10);

// The write end of the self-pipe the signal handler reports to (-1 outside launch_workers).
volatile sig_atomic_t g_signal_pipe = -1;

void on_signal(int signo) {
  const int saved = errno;
  if (g_signal_pipe >= 0) {
    const unsigned char byte = static_cast<unsigned char>(signo);
    [[maybe_unused]] ssize_t n = ::write(g_signal_pipe, &byte, 1);
  }
  errno = saved;
}

// A port nobody listens on now: bind port 0, read what the kernel chose, close. Another process
// could take it before rank 0 binds it, as with torchrun; the rendezvous then names the port.
int64_t free_port() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  check(fd >= 0, "launch: cannot open a socket to find a free port: ", std::strerror(errno));
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_ANY);
  addr.sin_port = 0;
  socklen_t len = sizeof(addr);
  const bool ok = ::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) == 0 &&
                  ::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len) == 0;
  const int err = errno;
  ::close(fd);
  check(ok, "launch: cannot bind a socket to find a free port: ", std::strerror(err));
  return ntohs(addr.sin_port);
}

bool is_executable(const std::string& path) {
  struct stat st {};
  return ::stat(path.c_str(), &st) == 0 && S_ISREG(st.st_mode) && ::access(path.c_str(), X_OK) == 0;
}

// The file execv runs for `program`: a path as given, a bare name through PATH, and this very
// program through /proc/self/exe (which holds even when argv[0] was relative to another folder).
std::string resolve_program(const std::string& program) {
  std::string found;
  if (program.find('/') != std::string::npos) {
    found = program;
  } else if (const char* path = std::getenv("PATH")) {
    const std::string dirs = path;
    size_t start = 0;
    while (start <= dirs.size()) {
      const size_t end = std::min(dirs.find(':', start), dirs.size());
      const std::string dir = end > start ? dirs.substr(start, end - start) : ".";
      if (is_executable(dir + "/" + program)) {
        found = dir + "/" + program;
        break;
      }
      start = end + 1;
    }
  }
  std::error_code ec;
  const auto self = std::filesystem::read_symlink("/proc/self/exe", ec);
  if (!found.empty() && !ec && std::filesystem::equivalent(found, self, ec)) return self.string();
  check(!found.empty() && is_executable(found), "launch: program '", program, "' is not an executable file",
        program.find('/') == std::string::npos ? " on PATH" : "");
  return found;
}

// One worker's process and the pipes its stdout/stderr arrive on.
struct Worker {
  int64_t rank = 0;
  pid_t pid = -1;
  int status = -1;         // exit status once reaped (-1 while running)
  int out[2] = {-1, -1};   // read ends: stdout, stderr
  std::string pending[2];  // a partial line per stream
  std::string prefix;
};

// Writes all of `text` to `fd` (retrying short writes).
void write_all(int fd, const std::string& text) {
  size_t done = 0;
  while (done < text.size()) {
    const ssize_t n = ::write(fd, text.data() + done, text.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) return;  // our own stdout is gone; nothing better to do with the output
    done += static_cast<size_t>(n);
  }
}

// Relays the complete lines in `w.pending[stream]` (all of it when `flush`), prefixed.
void relay(Worker& w, int stream, bool flush) {
  auto& buf = w.pending[stream];
  const int fd = stream == 0 ? STDOUT_FILENO : STDERR_FILENO;
  std::string out;
  size_t start = 0;
  for (size_t nl; (nl = buf.find('\n', start)) != std::string::npos; start = nl + 1) {
    out += w.prefix;
    out.append(buf, start, nl + 1 - start);
  }
  buf.erase(0, start);
  if (flush && !buf.empty()) {
    out += w.prefix + buf + "\n";
    buf.clear();
  }
  if (!out.empty()) write_all(fd, out);
}

// Reads what is available on `fd` (stream `stream` of `w`); closes it at end of file.
void drain(Worker& w, int stream) {
  char chunk[65536];
  const ssize_t n = ::read(w.out[stream], chunk, sizeof(chunk));
  if (n < 0 && (errno == EINTR || errno == EAGAIN)) return;
  if (n <= 0) {
    ::close(w.out[stream]);
    w.out[stream] = -1;
    relay(w, stream, true);
    return;
  }
  w.pending[stream].append(chunk, static_cast<size_t>(n));
  relay(w, stream, false);
}

int exit_code(int status) {
  if (WIFEXITED(status)) return WEXITSTATUS(status);
  if (WIFSIGNALED(status)) return 128 + WTERMSIG(status);
  return 1;
}

// Sends `signo` to every running worker's process group (the worker and whatever it started).
void signal_all(std::vector<Worker>& workers, int signo) {
  for (auto& w : workers) {
    if (w.pid > 0 && w.status < 0) ::kill(-w.pid, signo);
  }
}

// Restores the signal dispositions and closes the self-pipe when launch_workers returns.
class SignalScope {
 public:
  SignalScope() {
    check(::pipe2(pipe_, O_CLOEXEC | O_NONBLOCK) == 0, "launch: cannot create a pipe: ", std::strerror(errno));
    g_signal_pipe = pipe_[1];
    struct sigaction action {};
    action.sa_handler = on_signal;
    sigemptyset(&action.sa_mask);
    action.sa_flags = SA_RESTART;
    ::sigaction(SIGINT, &action, &old_int_);
    ::sigaction(SIGTERM, &action, &old_term_);
  }
  ~SignalScope() {
    ::sigaction(SIGINT, &old_int_, nullptr);
    ::sigaction(SIGTERM, &old_term_, nullptr);
    g_signal_pipe = -1;
    ::close(pipe_[0]);
    ::close(pipe_[1]);
  }
  SignalScope(const SignalScope&) = delete;
  SignalScope& operator=(const SignalScope&) = delete;
  int read_end() const { return pipe_[0]; }

 private:
  int pipe_[2] = {-1, -1};
  struct sigaction old_int_ {};
  struct sigaction old_term_ {};
};

void check_options(const LaunchOptions& options, const std::vector<std::string>& argv) {
  check(options.nproc_per_node >= 1 && options.nproc_per_node <= 1024,
        "launch: --nproc-per-node=", options.nproc_per_node, " must be in 1..1024");
  check(options.nnodes >= 1, "launch: --nnodes=", options.nnodes, " must be at least 1");
  check(options.node_rank >= 0 && options.node_rank < options.nnodes, "launch: --node-rank=", options.node_rank,
        " must be in 0..", options.nnodes - 1, " (--nnodes=", options.nnodes, ")");
  check(options.master_port >= 0 && options.master_port <= 65535, "launch: --master-port=", options.master_port,
        " must be in 0..65535");
  check(
      options.master_port != 0 || options.nnodes == 1,
      "launch: --master-port=0 (a free local port) works on one node only; give every node the same port for --nnodes=",
      options.nnodes);
  check(!options.master_addr.empty(), "launch: --master-addr is empty");
  check(!argv.empty() && !argv[0].empty(), "launch: no program to run");
}

// The environment every worker shares: ours without the variables the launcher owns, then the
// world's (torchrun's names). Built before fork: between fork and exec only async-signal-safe
// calls are allowed (the parent may have other threads).
std::vector<std::string> shared_environment(const LaunchOptions& options, int64_t port) {
  std::vector<std::string> env;
  const char* kOwned[] = {
      "RANK=", "WORLD_SIZE=", "LOCAL_RANK=", "LOCAL_WORLD_SIZE=", "GROUP_RANK=", "MASTER_ADDR=", "MASTER_PORT="};
  for (char** e = environ; *e != nullptr; ++e) {
    bool owned = false;
    for (const char* key : kOwned) owned = owned || std::strncmp(*e, key, std::strlen(key)) == 0;
    if (!owned) env.emplace_back(*e);
  }
  // Several CPU workers each using every core would oversubscribe them (torchrun sets 1; a
  // share of the cores keeps single-node CPU runs fast). An explicit setting wins.
  if (std::getenv("OMP_NUM_THREADS") == nullptr && options.nproc_per_node > 1) {
    const int64_t cores = std::max<int64_t>(1, std::thread::hardware_concurrency());
    env.push_back("OMP_NUM_THREADS=" + std::to_string(std::max<int64_t>(1, cores / options.nproc_per_node)));
  }
  env.push_back("WORLD_SIZE=" + std::to_string(options.nnodes * options.nproc_per_node));
  env.push_back("LOCAL_WORLD_SIZE=" + std::to_string(options.nproc_per_node));
  env.push_back("GROUP_RANK=" + std::to_string(options.node_rank));
  env.push_back("MASTER_ADDR=" + options.master_addr);
  env.push_back("MASTER_PORT=" + std::to_string(port));
  return env;
}

// The child's side of the fork: its own process group, so a terminal's Ctrl-C reaches the
// launcher once and the launcher forwards it once; gone with the launcher if that dies without
// stopping it; stdout and stderr into the pipes. Reports exec's errno on `exec_fd`.
[[noreturn]] void exec_worker(pid_t launcher, int out_fd, int err_fd, int exec_fd, const std::string& program,
                              char* const* args, char* const* envp) {
  ::setpgid(0, 0);
  ::prctl(PR_SET_PDEATHSIG, SIGTERM);
  if (::getppid() != launcher) ::_exit(127);
  struct sigaction dfl {};
  dfl.sa_handler = SIG_DFL;
  ::sigaction(SIGINT, &dfl, nullptr);
  ::sigaction(SIGTERM, &dfl, nullptr);
  sigset_t none;
  sigemptyset(&none);
  ::sigprocmask(SIG_SETMASK, &none, nullptr);
  ::dup2(out_fd, STDOUT_FILENO);  // dup2 clears O_CLOEXEC on the copies
  ::dup2(err_fd, STDERR_FILENO);
  ::execve(program.c_str(), args, envp);
  const int err = errno;
  [[maybe_unused]] ssize_t n = ::write(exec_fd, &err, sizeof(err));
  ::_exit(127);
}

// Starts worker `w` with `env` plus its ranks. Returns "" once it runs, else what went wrong.
std::string spawn(Worker& w, int64_t local, const std::string& program, char* const* args,
                  std::vector<std::string> env) {
  env.push_back("RANK=" + std::to_string(w.rank));
  env.push_back("LOCAL_RANK=" + std::to_string(local));
  std::vector<char*> envp;
  for (const auto& e : env) envp.push_back(const_cast<char*>(e.c_str()));
  envp.push_back(nullptr);

  int out_pipe[2], err_pipe[2], exec_pipe[2];
  if (::pipe2(out_pipe, O_CLOEXEC) != 0 || ::pipe2(err_pipe, O_CLOEXEC) != 0 || ::pipe2(exec_pipe, O_CLOEXEC) != 0)
    return std::string("cannot create pipes: ") + std::strerror(errno);
  const pid_t launcher = ::getpid();
  const pid_t pid = ::fork();
  if (pid < 0) {
    const std::string error = std::string("fork failed: ") + std::strerror(errno);
    for (int fd : {out_pipe[0], out_pipe[1], err_pipe[0], err_pipe[1], exec_pipe[0], exec_pipe[1]}) ::close(fd);
    return error;
  }
  if (pid == 0) exec_worker(launcher, out_pipe[1], err_pipe[1], exec_pipe[1], program, args, envp.data());
  ::setpgid(pid, pid);  // also here: whichever runs first, the group exists before any kill
  w.pid = pid;
  ::close(out_pipe[1]);
  ::close(err_pipe[1]);
  ::close(exec_pipe[1]);
  w.out[0] = out_pipe[0];
  w.out[1] = err_pipe[0];
  // The exec pipe closes on a successful exec and carries errno otherwise.
  int err = 0;
  ssize_t n;
  do {
    n = ::read(exec_pipe[0], &err, sizeof(err));
  } while (n < 0 && errno == EINTR);
  ::close(exec_pipe[0]);
  if (n == static_cast<ssize_t>(sizeof(err))) return "cannot run '" + program + "': " + std::strerror(err);
  return "";
}

// Waits for every worker while relaying their output: the first failure (or a forwarded
// signal) stops the others with SIGTERM, and SIGKILL after kStopGrace.
class Supervisor {
 public:
  Supervisor(std::vector<Worker>& workers, const SignalScope& signals) : workers_(workers), signals_(signals) {}

  // Returns the first failure's exit code (128 + signal for a forwarded one), 0 if none.
  int run(bool stop_at_once) {
    if (stop_at_once) stop(0);
    for (;;) {
      const bool running = reap();
      bool open_pipes = false;
      for (const auto& w : workers_) open_pipes = open_pipes || w.out[0] >= 0 || w.out[1] >= 0;
      if (!running && !open_pipes) break;
      if (stopping_ && !killed_ && running && std::chrono::steady_clock::now() > deadline_) {
        signal_all(workers_, SIGKILL);
        killed_ = true;
      }
      if (!pump(running)) break;
    }
    return first_failure_;
  }

 private:
  void stop(int code) {
    if (stopping_) return;
    stopping_ = true;
    deadline_ = std::chrono::steady_clock::now() + kStopGrace;
    if (first_failure_ == 0) first_failure_ = code;
  }

  // Reaps whoever finished; true while any worker runs.
  bool reap() {
    bool running = false;
    for (auto& w : workers_) {
      if (w.pid <= 0 || w.status >= 0) continue;
      int status = 0;
      const pid_t r = ::waitpid(w.pid, &status, WNOHANG);
      if (r == w.pid) {
        w.status = status;
        const int code = exit_code(status);
        if (code != 0 && !stopping_) {
          stop(code);
          signal_all(workers_, SIGTERM);
        }
      } else if (r < 0 && errno == ECHILD) {
        w.status = 0;  // reaped elsewhere (a SIGCHLD handler of the host program)
      } else {
        running = true;
      }
    }
    return running;
  }

  // Relays what arrived on the workers' pipes and forwards received signals; false on a poll
  // error.
  bool pump(bool running) {
    std::vector<pollfd> fds;
    std::vector<std::pair<Worker*, int>> owners;
    fds.push_back({signals_.read_end(), POLLIN, 0});
    owners.emplace_back(nullptr, 0);
    for (auto& w : workers_) {
      for (int s = 0; s < 2; ++s) {
        if (w.out[s] < 0) continue;
        fds.push_back({w.out[s], POLLIN, 0});
        owners.emplace_back(&w, s);
      }
    }
    // A worker's own children may hold its pipes open after it exited: once no worker runs,
    // take only what is already there.
    const int ready = ::poll(fds.data(), fds.size(), running ? 100 : 0);
    if (ready < 0 && errno != EINTR) return false;
    if (ready == 0 && !running) {
      for (auto& w : workers_) {
        for (int s = 0; s < 2; ++s) {
          if (w.out[s] < 0) continue;
          relay(w, s, true);
          ::close(w.out[s]);
          w.out[s] = -1;
        }
      }
      return true;
    }
    for (size_t i = 0; i < fds.size(); ++i) {
      if ((fds[i].revents & (POLLIN | POLLHUP | POLLERR)) == 0) continue;
      if (owners[i].first != nullptr) {
        drain(*owners[i].first, owners[i].second);
        continue;
      }
      unsigned char signo = 0;
      while (::read(signals_.read_end(), &signo, 1) == 1) {
        // Forwarded as received; a second signal after the grace escalates like a failure does.
        signal_all(workers_, signo);
        stop(128 + signo);
      }
    }
    return true;
  }

  std::vector<Worker>& workers_;
  const SignalScope& signals_;
  int first_failure_ = 0;
  bool stopping_ = false;
  bool killed_ = false;
  std::chrono::steady_clock::time_point deadline_ = std::chrono::steady_clock::now() + kStopGrace;
};

}  // namespace

bool is_launched_worker() { return std::getenv("RANK") != nullptr; }

int launch_workers(const LaunchOptions& options, const std::vector<std::string>& argv) {
  check_options(options, argv);
  const std::string program = resolve_program(argv[0]);
  const int64_t port = options.master_port == 0 ? free_port() : options.master_port;
  const std::vector<std::string> env = shared_environment(options, port);
  std::vector<char*> args;
  for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);

  SignalScope signals;
  std::vector<Worker> workers(static_cast<size_t>(options.nproc_per_node));
  std::string start_error;
  for (int64_t local = 0; local < options.nproc_per_node && start_error.empty(); ++local) {
    Worker& w = workers[static_cast<size_t>(local)];
    w.rank = options.node_rank * options.nproc_per_node + local;
    w.prefix = w.rank == 0 ? "" : "[rank " + std::to_string(w.rank) + "] ";
    start_error = spawn(w, local, program, args.data(), env);
  }
  if (!start_error.empty()) signal_all(workers, SIGTERM);
  const int first_failure = Supervisor(workers, signals).run(!start_error.empty());
  check(start_error.empty(), "launch: ", start_error);
  if (first_failure != 0) return first_failure;
  for (const auto& w : workers) {
    const int code = w.status >= 0 ? exit_code(w.status) : 1;
    if (code != 0) return code;
  }
  return 0;
}

}  // namespace fibertune
