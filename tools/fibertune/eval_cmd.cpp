// `fibertune eval`: evaluate a policy on the embedded pick-place benchmark with paired seeds,
// printing and writing per-colour and pooled contact / lift / success counts with Wilson 95%
// intervals (the paper's Table 2 layout). The policy is the scripted expert (--policy expert,
// the benchmark's ceiling) or a trained checkpoint (--checkpoint DIR, eval/model_policy.h); the
// report also times the policy's queries and the episodes.
#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "commands.h"
#include "core/atomic_file.h"
#include "core/error.h"
#include "nn/runtime.h"

#if FIBERTUNE_HAVE_SIM
#include "eval/expert_policy.h"
#include "eval/model_policy.h"
#include "eval/runner.h"
#include "sim/pickplace_env.h"
#endif
#if FIBERTUNE_HAVE_SIM && FIBERTUNE_HAVE_SERVE
#include "serve/remote_policy.h"
#endif

namespace fibertune::cli {
namespace {

struct EvalArgs {
  std::string policy = "expert";
  std::string env = "pickplace";
  bool policy_given = false;  // --policy appeared on the command line
  std::string checkpoint;
  std::string server;
  std::string obs_map = "lerobot";
  bool send_seed = true;
  std::string device = "cpu";
  std::string dtype;
  std::string stats;
  std::string tokenizer;
  int trials_per_color = 32;
  std::vector<std::string> colors = {"yellow", "orange", "purple", "green"};
  std::vector<std::string> held_out = {"green"};
  uint64_t seed = 0;
  int replan_steps = 5;
  double temporal_ensemble = 0.0;
  bool ensemble_given = false;  // --temporal-ensemble appeared on the command line
  int horizon = 10;
  int videos = 2;
  std::string out;
  int size = 128;
  int distractors = 0;
  std::string layout = "standard";
  std::string renderer = "osmesa";
  bool json = false;
};

#if FIBERTUNE_HAVE_SIM
// This thread's CPU seconds: with --threads 1 the policy computes on the calling thread, so
// this is its cost even on a machine shared with other work (where wall time is not).
double thread_cpu_seconds() {
  timespec t{};
  ::clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

double median_ms(std::vector<double> seconds) {
  if (seconds.empty()) return 0;
  std::nth_element(seconds.begin(), seconds.begin() + seconds.size() / 2, seconds.end());
  return 1e3 * seconds[seconds.size() / 2];
}

// Times every query of the policy it forwards to (the runner's loop around it is the env's).
class TimedPolicy : public eval::Policy {
 public:
  explicit TimedPolicy(eval::Policy& inner) : inner_(inner) {}
  std::string name() const override { return inner_.name(); }
  void reset(uint64_t episode_seed) override { inner_.reset(episode_seed); }
  torch::Tensor sample_actions(const eval::Observation& obs) override {
    const auto start = std::chrono::steady_clock::now();
    const double cpu_start = thread_cpu_seconds();
    auto out = inner_.sample_actions(obs);
    cpu_seconds_.push_back(thread_cpu_seconds() - cpu_start);
    seconds_.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
    return out;
  }
  bool needs_images() const override { return inner_.needs_images(); }

  // Query count, total wall seconds, mean and median wall milliseconds, and the median of the
  // calling thread's CPU milliseconds.
  nlohmann::json summary() const {
    double total = 0;
    for (double s : seconds_) total += s;
    const auto n = static_cast<double>(seconds_.size());
    return {{"queries", seconds_.size()},
            {"seconds", total},
            {"mean_ms", seconds_.empty() ? 0.0 : 1e3 * total / n},
            {"median_ms", median_ms(seconds_)},
            {"median_thread_cpu_ms", median_ms(cpu_seconds_)}};
  }

 private:
  eval::Policy& inner_;
  std::vector<double> seconds_, cpu_seconds_;
};
#endif

#if FIBERTUNE_HAVE_SIM
// The policy behind --server, keyed as `--obs-map` names (lerobot: the recorder's dataset keys).
std::unique_ptr<eval::Policy> remote_policy(const EvalArgs& a, const eval::Env& env, int64_t& horizon) {
#if FIBERTUNE_HAVE_SERVE
  std::vector<std::string> keys;
  for (const auto& c : env.camera_names()) keys.push_back(std::string(eval::kImageKeyPrefix) + c);
  auto remote = std::make_unique<serve::RemotePolicy>(
      serve::RemotePolicyOptions{a.server, serve::obs_map(a.obs_map, keys), env.camera_names(), a.send_seed});
  const auto& meta = remote->metadata();
  if (const auto it = meta.find("action_horizon"); it != meta.end() && std::holds_alternative<int64_t>(it->second))
    horizon = std::get<int64_t>(it->second);
  return remote;
#else
  (void)env, (void)horizon;
  fail("'fibertune eval --server' is not available: it was built without Boost.Beast or msgpack-cxx (Debian: ",
       "libboost-dev libmsgpack-cxx-dev; then rebuild); --server was ", a.server);
#endif
}
#endif

void run_eval(const EvalArgs& a) {
  const bool learned = !a.checkpoint.empty();
  const bool remote = !a.server.empty();
  check(!(learned && a.policy_given) && !(remote && (learned || a.policy_given)), "--checkpoint, --server and ",
        "--policy are mutually exclusive: --checkpoint DIR evaluates a trained policy in process, --server URL a ",
        "served one, --policy expert the scripted expert");
  check(learned || a.policy == "expert", "unknown --policy '", a.policy,
        "' (available: expert; a trained policy is --checkpoint DIR)");
  check(a.env == "pickplace", "unknown --env '", a.env, "' (available: pickplace)");
#if FIBERTUNE_HAVE_SIM
  // The checkpoint first: a bad path fails before the renderer starts.
  std::unique_ptr<eval::Policy> chosen;
  int64_t horizon = a.horizon;
  if (learned) {
    auto model = std::make_unique<eval::ModelPolicy>(a.checkpoint,
                                                     eval::ModelPolicyOptions{a.device, a.dtype, a.stats, a.tokenizer});
    horizon = model->horizon();
    chosen = std::move(model);
  } else if (!remote) {
    check(a.horizon >= 1, "--horizon must be >= 1");
    chosen = std::make_unique<eval::ExpertPolicy>(a.horizon);
  }
  sim::PickPlaceOptions eo;
  eo.scene.image_width = eo.scene.image_height = a.size;
  eo.scene.num_distractors = a.distractors;
  eo.layout = sim::parse_layout(a.layout);
  eo.renderer = sim::parse_gl_backend(a.renderer);
  eo.render = false;  // the runner turns rendering on when the policy or a video needs it
  sim::PickPlaceEnv env(eo);
  if (learned) {
    const auto& p = static_cast<eval::ModelPolicy&>(*chosen).processor();
    check(p.action_dim == env.action_dim() && p.state_dim == static_cast<int64_t>(sim::kNumJoints), "checkpoint ",
          chosen->name(), " was trained on state / action widths ", p.state_dim, " / ", p.action_dim, "; ", a.env,
          " has ", sim::kNumJoints, " / ", env.action_dim());
  }
  if (remote) chosen = remote_policy(a, env, horizon);
  TimedPolicy policy(*chosen);
  eval::RunnerOptions ro;
  ro.conditions = a.colors;
  ro.held_out.clear();
  for (const auto& h : a.held_out)
    if (std::find(a.colors.begin(), a.colors.end(), h) != a.colors.end()) ro.held_out.push_back(h);
  ro.trials_per_condition = a.trials_per_color;
  ro.seed = a.seed;
  ro.replan_steps = a.replan_steps;
  if (a.ensemble_given) ro.temporal_ensemble = a.temporal_ensemble;
  if (!a.out.empty()) {
    ro.videos_per_condition = a.videos;
    ro.video_dir = std::filesystem::path(a.out) / "videos";
  }
  // A progress line rewritten in place on a terminal; in a log, one line at the end.
  ro.progress = [tty = ::isatty(STDERR_FILENO) == 1](int64_t done, int64_t total) {
    if (!tty && done != total) return;
    fmt::print(stderr, "{}eval: {}/{} trials{}", tty ? "\r" : "", static_cast<long long>(done),
               static_cast<long long>(total), done == total ? "\n" : "");
  };
  const auto start = std::chrono::steady_clock::now();
  const auto report = eval::run_evaluation(env, policy, ro, a.env);
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  nlohmann::json j = report.to_json();
  nlohmann::json config = {
      {"policy", learned  ? "checkpoint"
                 : remote ? "server"
                          : a.policy},
      {"env", a.env},
      {"trials_per_color", a.trials_per_color},
      {"colors", a.colors},
      {"held_out", ro.held_out},
      {"seed", a.seed},
      {"replan_steps", a.replan_steps},
      {"temporal_ensemble", a.ensemble_given ? nlohmann::json(a.temporal_ensemble) : nlohmann::json(nullptr)},
      {"horizon", horizon},
      {"size", a.size},
      {"distractors", a.distractors},
      {"layout", a.layout},
      {"renderer", a.renderer},
      {"control_hz", env.control_hz()},
      {"max_steps", env.max_steps()}};
  if (learned) {
    config["checkpoint"] = chosen->name();
    config["device"] = a.device;
    config["dtype"] = a.dtype.empty() ? static_cast<eval::ModelPolicy&>(*chosen).processor().policy.dtype : a.dtype;
  }
  if (remote) {
    config["server"] = a.server;
    config["obs_map"] = a.obs_map;
    config["send_seed"] = a.send_seed;
  }
  j["provenance"] = {{"runtime", runtime_summary()}, {"config", config}};
  const auto episodes = static_cast<double>(report.trials.size());
  j["timing"] = {{"seconds", seconds},
                 {"episodes_per_second", seconds > 0 ? episodes / seconds : 0.0},
                 {"policy", policy.summary()}};
  if (!a.out.empty()) {
    std::filesystem::create_directories(a.out);
    write_file_atomically(std::filesystem::path(a.out) / "eval.json", j.dump(2) + "\n");
  }
  if (a.json) {
    std::cout << j.dump() << "\n";
  } else {
    std::cout << "policy " << report.policy << " on " << report.env << ", " << a.trials_per_color
              << " trials per colour, seed " << a.seed << "\n"
              << report.table();
    const auto& t = j["timing"];
    fmt::print("{:.1f} s, {:.3f} episodes/s; policy {} queries, median {:.2f} ms (thread CPU {:.2f} ms)\n", seconds,
               t["episodes_per_second"].get<double>(), static_cast<long long>(t["policy"]["queries"].get<int64_t>()),
               t["policy"]["median_ms"].get<double>(), t["policy"]["median_thread_cpu_ms"].get<double>());
  }
#else
  fail("'fibertune eval --env pickplace' is not available: the pick-place benchmark was not ",
       "built (MuJoCo or the GL headers were not found at configure time; Debian: ",
       "libmujoco-dev libosmesa6-dev libegl-dev)");
#endif
}

}  // namespace

void register_eval(CLI::App& app, Action& action) {
  static EvalArgs args;
  auto* e = app.add_subcommand(
      "eval", "Evaluate the scripted expert or a trained checkpoint on the embedded pick-place benchmark");
  auto* policy =
      e->add_option("--policy", args.policy, "Policy: expert (a trained one: --checkpoint)")->capture_default_str();
  e->add_option("--env", args.env, "Environment: pickplace")->capture_default_str();
  e->add_option("--checkpoint", args.checkpoint,
                "A trained policy: a run directory, its checkpoints/, a step directory or its pretrained_model/, a "
                "policy folder, or a LeRobot policy folder (with --stats)");
  e->add_option("--stats", args.stats, "A LeRobot policy folder's dataset statistics (DATASET/meta/stats.json)");
  e->add_option("--tokenizer", args.tokenizer, "A SentencePiece model replacing the policy's (PaliGemma's for pi05)");
  e->add_option("--server", args.server,
                "A served policy (openpi's websocket protocol, e.g. `fibertune serve`): ws://HOST:PORT");
  e->add_option("--obs-map", args.obs_map, "Observation keys sent to --server: lerobot, libero, calvin or a JSON file")
      ->capture_default_str();
  e->add_flag("!--no-seed", args.send_seed,
              "Do not send --server the sampling seed of each query (fibertune/sample_seed)");
  e->add_option("--device", args.device, "Device for --checkpoint: cpu, cuda, cuda:N")->capture_default_str();
  e->add_option("--dtype", args.dtype, "Precision for --checkpoint: float32 or bfloat16 (default: the checkpoint's)");
  e->add_option("--trials-per-color", args.trials_per_color, "Trials per block colour")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  e->add_option("--colors", args.colors, "Block colours, comma-separated")->delimiter(',')->capture_default_str();
  e->add_option("--held-out", args.held_out, "Held-out (OOD) colours among --colors")
      ->delimiter(',')
      ->capture_default_str();
  e->add_option("--seed", args.seed, "Base of the paired episode seeds")->capture_default_str();
  e->add_option("--replan-steps", args.replan_steps, "Actions executed per chunk before replanning")
      ->capture_default_str();
  auto* ensemble =
      e->add_option("--temporal-ensemble", args.temporal_ensemble,
                    "Execute the mean of every chunk covering a step, weights exp(-COEFF i) with i = 0 the "
                    "oldest (ACT's temporal ensembling; use with --replan-steps 1)");
  e->add_option("--horizon", args.horizon, "Expert chunk length (a checkpoint uses its own)")->capture_default_str();
  e->add_option("--videos", args.videos, "Rollout videos saved per colour (with --out)")->capture_default_str();
  e->add_option("--out", args.out, "Folder for eval.json and videos/");
  e->add_option("--size", args.size,
                "Camera width and height (for --checkpoint: the size its training data was recorded at)")
      ->capture_default_str();
  e->add_option("--distractors", args.distractors, "Distractor cubes (0..4)")->capture_default_str();
  e->add_option("--layout", args.layout, "Block and box placement: standard, mirrored or near-box")
      ->capture_default_str();
  e->add_option("--renderer", args.renderer, "osmesa or egl")->capture_default_str();
  e->add_flag("--json", args.json, "Print the report as one JSON object");
  e->callback([&action, policy, ensemble] {
    args.policy_given = policy->count() > 0;
    args.ensemble_given = ensemble->count() > 0;
    action = [] { run_eval(args); };
  });
}

}  // namespace fibertune::cli
