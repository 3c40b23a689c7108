#include "bench/train_bench.h"

#include <fmt/format.h>
#include <signal.h>
#include <sys/wait.h>
#include <torch/torch.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

#include <cmath>
#include <map>

#include "bench/timing.h"
#include "core/error.h"
#include "core/log.h"
#include "data/episode.h"
#include "data/lerobot/dataset.h"
#include "data/lerobot/info.h"
#include "data/lerobot/writer.h"
#include "data/loader.h"
#include "nn/device.h"
#include "nn/runtime.h"
#include "train/trainer.h"

namespace fibertune::bench {
namespace {

namespace fs = std::filesystem;

const char* kFront = "observation.images.front";
const char* kWrist = "observation.images.wrist";

// Four episodes of 40 frames with a front and a wrist camera at the policy's 64 x 64, stored as
// PNG `image` features so that builds without FFmpeg (FIBERTUNE_MINIMAL) run the bench too.
void write_bench_dataset(const fs::path& dir) {
  std::vector<FeatureSpec> features = {
      {"observation.state", FeatureType::kFloat32, {6}, {}, nullptr},
      {"action", FeatureType::kFloat32, {6}, {}, nullptr},
      {kFront, FeatureType::kImage, {64, 64, 3}, {}, nullptr},
      {kWrist, FeatureType::kImage, {64, 64, 3}, {}, nullptr},
  };
  LeRobotWriter writer(dir, features, {});
  for (int64_t e = 0; e < 4; ++e) {
    const int64_t n = 40;
    Episode ep;
    ep.task = "pick up the block";
    auto t = torch::arange(n, torch::kFloat).view({n, 1}) / n;
    auto j = torch::arange(6, torch::kFloat).view({1, 6});
    ep.features["observation.state"] = torch::sin(t * 3 + j + e).contiguous();
    ep.features["action"] = torch::cos(t * 2 + j - e).contiguous();
    for (const char* key : {kFront, kWrist}) {
      auto frames = torch::full({n, 64, 64, 3}, 60 + 30 * e, torch::kByte);
      for (int64_t i = 0; i < n; ++i) frames[i].slice(0, i, i + 16).slice(1, 2 * e, 2 * e + 16).fill_(220);
      ep.cameras[key] = frames;
    }
    writer.add_episode(ep);
  }
  writer.finish();
}

// `n` processes that each spin on a core while the object lives: other work holding cores. The
// children only loop (nothing that is unsafe after fork in a threaded process) until SIGKILL.
class BusyCores {
 public:
  explicit BusyCores(int n) {
    for (int i = 0; i < n; ++i) {
      const pid_t pid = ::fork();
      if (pid == 0) {
        volatile uint64_t spin = 0;
        for (;;) spin = spin + 1;
      }
      if (pid < 0) {
        stop();
        fail("train bench --busy-cores: fork failed: ", std::strerror(errno));
      }
      pids_.push_back(pid);
    }
  }
  ~BusyCores() { stop(); }
  BusyCores(const BusyCores&) = delete;
  BusyCores& operator=(const BusyCores&) = delete;

 private:
  void stop() {
    for (pid_t pid : pids_) ::kill(pid, SIGKILL);
    for (pid_t pid : pids_) ::waitpid(pid, nullptr, 0);
    pids_.clear();
  }
  std::vector<pid_t> pids_;
};

struct VariantTiming {
  double median_s = 0, mean_s = 0;
  std::optional<uint64_t> peak_bytes;
};

// The timed steps of one short training run of `variant` on the bench dataset.
VariantTiming time_variant(const TrainBenchOptions& options, const fs::path& dataset, const fs::path& run_dir,
                           Variant variant, const torch::Device& device) {
  TrainOptions o;
  o.output_dir = run_dir;
  o.steps = options.warmup_steps + options.steps;
  o.grad_accum = options.grad_accum;
  o.log_every = 1;
  o.save_every = o.steps + 1;  // only the final checkpoint, after the timed steps
  o.data.dataset = dataset;
  o.data.loader.batch_size = options.batch_size;
  o.data.loader.num_workers = options.num_workers;
  o.device = options.device;
  o.policy.name = options.policy;
  o.policy.dtype = options.dtype;
  o.teacher.name = options.teacher;
  o.objective.variant = variant;
  o.objective.adapter_hidden = options.adapter_hidden;
  o.objective.schedule.warmup_steps = 0;  // the terms are computed from step 0
  std::vector<double> step_s;
  const auto quiet = log_level();
  set_log_level(LogLevel::kError);
  reset_peak_memory(device);
  train(o, [&](const StepMetrics& m) {
    if (m.step >= options.warmup_steps && m.samples_per_s > 0)
      step_s.push_back(static_cast<double>(options.batch_size * options.grad_accum) / m.samples_per_s);
  });
  set_log_level(quiet);
  fs::remove_all(o.output_dir);
  VariantTiming t;
  for (double s : step_s) t.mean_s += s / static_cast<double>(step_s.size());
  t.median_s = median(step_s);
  t.peak_bytes = peak_memory_bytes(device);
  return t;
}

// The loader's share of a step: the same batches, decoded inline, without the model.
double loader_batch_seconds(const TrainBenchOptions& options, const fs::path& dataset) {
  std::shared_ptr<const LeRobotDataset> source = LeRobotDataset::open(dataset);
  LoaderOptions lo;
  lo.batch_size = options.batch_size;
  lo.num_workers = 0;
  lo.image_size = 64;
  lo.cameras = {{kFront, kFront}, {kWrist, kWrist}};
  lo.stats = source->stats();
  Loader loader(source, lo);
  std::vector<double> batch_s;
  for (int64_t i = 0; i < options.warmup_steps + options.steps; ++i) batch_s.push_back(seconds([&] { loader.next(); }));
  return median(batch_s);
}

}  // namespace

nlohmann::json run_train_bench(const TrainBenchOptions& options) {
  const fs::path work = options.work_dir.empty()
                            ? fs::temp_directory_path() / ("fibertune_train_bench_" + std::to_string(::getpid()))
                            : options.work_dir;
  fs::remove_all(work);
  fs::create_directories(work);
  const fs::path dataset = work / "dataset";
  write_bench_dataset(dataset);

  const torch::Device device = parse_device(options.device, "train bench --device");
  check(options.busy_cores >= 0, "train bench --busy-cores: expected >= 0, got ", options.busy_cores);
  nlohmann::json rows = nlohmann::json::array(), ratios = nlohmann::json::array();
  std::map<int, double> loader_s;
  const double samples = static_cast<double>(options.batch_size * options.grad_accum);
  std::vector<int> busy_states = {0};
  if (options.busy_cores > 0) busy_states.push_back(options.busy_cores);
  for (int threads : options.threads) {
    std::map<std::pair<std::string, int>, double> median_of;  // (variant, busy cores) -> s/step
    for (const Variant variant : {Variant::kBaseline, Variant::kFiberTune}) {
      const std::string name(variant_name(variant));
      for (int busy : busy_states) {
        const BusyCores others(busy);
        const int used = configure_threads(threads);  // 0: the idle cores, counted beside the others
        const auto t =
            time_variant(options, dataset, work / ("run_" + name + "_" + std::to_string(threads)), variant, device);
        median_of[{name, busy}] = t.median_s;
        rows.push_back({{"threads", threads},
                        {"threads_used", used},
                        {"variant", name},
                        {"busy_cores", busy},
                        {"median_step_s", t.median_s},
                        {"mean_step_s", t.mean_s},
                        {"samples_per_s", samples / t.median_s},
                        {"peak_bytes", t.peak_bytes ? nlohmann::json(*t.peak_bytes) : nlohmann::json(nullptr)}});
      }
    }
    nlohmann::json ratio = {{"threads", threads},
                            {"fibertune_over_baseline", median_of[{"fibertune", 0}] / median_of[{"baseline", 0}]}};
    if (options.busy_cores > 0) {
      for (const char* name : {"baseline", "fibertune"})
        ratio[std::string(name) + "_busy_over_quiet"] = median_of[{name, options.busy_cores}] / median_of[{name, 0}];
    }
    ratios.push_back(ratio);
    loader_s[threads] = loader_batch_seconds(options, dataset);
  }
  fs::remove_all(work);
  nlohmann::json loader = nlohmann::json::object();
  for (const auto& [t, s] : loader_s) loader[std::to_string(t)] = s;
  return {{"policy", options.policy},
          {"teacher", options.teacher},
          {"device", device.str()},
          {"dtype", options.dtype},
          {"peak_memory_source", memory_source(device)},
          {"batch_size", options.batch_size},
          {"grad_accum", options.grad_accum},
          {"adapter_hidden", options.adapter_hidden},
          {"timed_steps", options.steps},
          {"busy_cores", options.busy_cores},
          {"num_workers", options.num_workers},
          {"runtime", runtime_summary()},
          {"rows", rows},
          {"ratios", ratios},
          {"loader_batch_s", loader}};
}

std::string format_train_bench(const nlohmann::json& r) {
  std::string out = fmt::format(
      "train bench: {}, batch {} x accum {}, adapter h {}, {} on {}, median of {} steps "
      "(loader inline)\n",
      r["policy"].get<std::string>(), r["batch_size"].dump(), r["grad_accum"].dump(), r["adapter_hidden"].dump(),
      r["dtype"].get<std::string>(), r["device"].get<std::string>(), r["timed_steps"].dump());
  constexpr const char* kRow = "{:<9}{:<6}{:<11}{:<6}{:<14}{:<12}{}\n";
  out += fmt::format(kRow, "threads", "used", "variant", "busy", "s/step", "samples/s", "peak MiB");
  for (const auto& row : r["rows"]) {
    const int threads = row["threads"].get<int>();
    const auto& peak = row["peak_bytes"];
    out += fmt::format(kRow, threads > 0 ? std::to_string(threads) : "auto", row.value("threads_used", threads),
                       row["variant"].get<std::string>(), row.value("busy_cores", 0),
                       fmt::format("{:.4g}", row["median_step_s"].get<double>()),
                       fmt::format("{:.4g}", row["samples_per_s"].get<double>()),
                       peak_mib(peak.is_null() ? std::nullopt : std::optional<uint64_t>(peak.get<uint64_t>())));
  }
  out += "peak memory: " + r["peak_memory_source"].get<std::string>() + "\n";
  for (const auto& ratio : r["ratios"]) {
    const int threads = ratio["threads"].get<int>();
    out += fmt::format("threads {}: fibertune / baseline = {:.3g}; loader alone {:.3g} s/batch", threads,
                       ratio["fibertune_over_baseline"].get<double>(),
                       r["loader_batch_s"][std::to_string(threads)].get<double>());
    for (const char* name : {"baseline", "fibertune"}) {
      const std::string key = std::string(name) + "_busy_over_quiet";
      if (ratio.contains(key))
        out += fmt::format("; {} beside {} busy core(s) = {:.3g}x", name, r["busy_cores"].dump(),
                           ratio[key].get<double>());
    }
    out += "\n";
  }
  return out;
}

}  // namespace fibertune::bench
