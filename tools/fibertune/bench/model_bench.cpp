#include "bench/model_bench.h"

#include <torch/torch.h>

#include <fmt/format.h>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <functional>
#include <nlohmann/json.hpp>

#include "bench/timing.h"
#include "core/atomic_file.h"
#include "core/error.h"
#include "models/configs.h"
#include "models/pi05.h"
#include "nn/device.h"
#include "objective/objective.h"

namespace fibertune {
namespace {

// C-RADIOv3-L's token width, the paper's teacher (its forward pass is not timed here).
constexpr int64_t kTeacherDim = 1024;

struct Timing {
  double median_s, min_s;
  std::optional<uint64_t> peak_bytes;
};

// One untimed warm-up call, then `repeat` timed calls, each ended by a device synchronisation.
// Peak memory covers the warm-up and the timed calls.
Timing time_it(int repeat, const torch::Device& device, const std::function<void()>& fn) {
  synchronize(device);
  reset_peak_memory(device);
  fn();
  synchronize(device);
  std::vector<double> s;
  for (int i = 0; i < repeat; ++i) {
    const auto t0 = std::chrono::steady_clock::now();
    fn();
    synchronize(device);
    s.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  }
  std::sort(s.begin(), s.end());
  return {s[s.size() / 2], s.front(), peak_memory_bytes(device)};
}

// Euler sampling without the cache: every step reruns the joint prefix + suffix pass. With
// actions = noise = x the training pass's x_t = t x + (1 - t) x is x itself.
torch::Tensor sample_uncached(Pi05& model, const Pi05Observation& obs, const torch::Tensor& noise) {
  torch::NoGradGuard no_grad;
  const int64_t steps = model->config.num_inference_steps, b = noise.size(0);
  const double dt = -1.0 / static_cast<double>(steps);
  auto x = noise;
  for (int64_t i = 0; i < steps; ++i) {
    const auto t = torch::full({b}, 1.0 + static_cast<double>(i) * dt, noise.options());
    x = x + dt * model->forward_train(obs, x, 0, {false}, {x, t}).v_t;
  }
  return x;
}

void print_table(const ModelBenchOptions& o, const torch::Device& device, int64_t len,
                 const std::vector<ModelBenchRow>& rows, double diff) {
  fmt::print("pi0.5 {}, {} on {}, batch {}, {} camera{}, {} prompt slots, {} threads, median of {}\n", o.config,
             o.dtype, device.str(), o.batch, o.cameras, o.cameras == 1 ? "" : "s", static_cast<long long>(len),
             torch::get_num_threads(), o.repeat);
  fmt::print("{:<20} {:>12} {:>12} {:>8} {:>10} {:>10}\n", "row", "median ms", "min ms", "ratio", "samples/s",
             "peak MiB");
  for (const auto& r : rows)
    fmt::print("{:<20} {:12.2f} {:12.2f} {:8.2f} {:10.1f} {:>10}\n", r.name, r.median_s * 1e3, r.min_s * 1e3, r.ratio,
               r.samples_per_s, bench::peak_mib(r.peak_bytes));
  fmt::print("peak memory: {}\n", memory_source(device));
  if (!std::isnan(diff)) fmt::print("cached vs uncached sampling: max |difference| {:.3g}\n", diff);
}

void write_json(const ModelBenchOptions& o, const torch::Device& device, const std::vector<ModelBenchRow>& rows,
                double diff) {
  nlohmann::json j = {{"config", o.config},
                      {"batch", o.batch},
                      {"cameras", o.cameras},
                      {"device", device.str()},
                      {"dtype", o.dtype},
                      {"threads", torch::get_num_threads()},
                      {"cache_max_abs_diff", std::isnan(diff) ? nlohmann::json(nullptr) : nlohmann::json(diff)},
                      {"peak_memory_source", memory_source(device)}};
  for (const auto& r : rows) {
    nlohmann::json row = {{"name", r.name},
                          {"median_s", r.median_s},
                          {"min_s", r.min_s},
                          {"ratio", r.ratio},
                          {"samples_per_s", r.samples_per_s}};
    row["peak_bytes"] = r.peak_bytes ? nlohmann::json(*r.peak_bytes) : nlohmann::json(nullptr);
    j["rows"].push_back(row);
  }
  write_file_atomically(o.json_path, j.dump(2) + "\n");
}

}  // namespace

std::vector<ModelBenchRow> run_model_bench(const ModelBenchOptions& o) {
  check(o.batch > 0 && o.cameras > 0 && o.repeat > 0, "model bench: batch, cameras and repeat must be positive");
  const auto config = pi05_config_named_or_file(o.config);
  const torch::Device device = parse_device(o.device, "model bench --device");
  torch::manual_seed(0);
  Pi05 model(config);
  check(o.dtype == "float32" || o.dtype == "bfloat16", "model bench --dtype: expected float32 or bfloat16, got '",
        o.dtype, "'");
  model->set_precision(o.dtype == "bfloat16" ? torch::kBFloat16 : torch::kFloat);
  model->to(device);
  auto gen = make_generator(0);
  const int64_t b = o.batch, s = config.vision.image_size, len = config.tokenizer_max_length;
  Pi05Observation obs;
  obs.images = (torch::rand({b, o.cameras, 3, s, s}, gen) * 2 - 1).to(device);
  obs.image_masks = torch::ones({b, o.cameras}, torch::kBool).to(device);
  obs.tokens = torch::randint(1, config.language.vocab, {b, len}, gen).to(device);
  obs.token_masks = torch::arange(len).lt(len * 3 / 4).unsqueeze(0).expand({b, len}).contiguous().to(device);
  const auto actions = torch::randn({b, config.chunk_size, config.max_action_dim}, gen).to(device);
  torch::optim::AdamW opt(model->parameters(), torch::optim::AdamWOptions(1e-4));

  // FiberTune on the hooked camera-0 tokens, against a fixed random teacher target.
  const FiberTuneHook hook{true};
  const int64_t tokens = model->forward_train(obs, actions, 0, hook, gen).hooked.size(1);
  Objective objective(ObjectiveOptions{}, config.language.width, kTeacherDim, config.max_action_dim, device);
  const auto teacher = torch::randn({b, tokens, kTeacherDim}, gen).to(device);
  const auto probe_target = actions.select(1, 0);
  int64_t step = 0;
  const auto train_step = [&](bool fibertune) {
    const auto out = model->forward_train(obs, actions, 0, {fibertune}, gen);
    auto loss = out.task_loss;
    if (fibertune) loss = loss + objective.compute(out.hooked, teacher, probe_target, step++).weighted;
    opt.zero_grad();
    loss.backward();
    opt.step();
  };

  std::vector<ModelBenchRow> rows;
  const auto add = [&](const std::string& name, const Timing& t, double reference_s) {
    rows.push_back({name, t.median_s, t.min_s, reference_s > 0 ? t.median_s / reference_s : 1.0,
                    static_cast<double>(b) / t.median_s, t.peak_bytes});
  };
  const auto train = time_it(o.repeat, device, [&] { train_step(false); });
  add("train", train, 0);
  double diff = std::nan("");
  if (!o.train_only) {
    model->gradient_checkpointing = true;
    add("train+recompute", time_it(o.repeat, device, [&] { train_step(false); }), train.median_s);
    model->gradient_checkpointing = false;
    add("fibertune", time_it(o.repeat, device, [&] { train_step(true); }), train.median_s);
    model->gradient_checkpointing = true;
    add("fibertune+recompute", time_it(o.repeat, device, [&] { train_step(true); }), train.median_s);
    model->gradient_checkpointing = false;

    const auto noise = torch::randn({b, config.chunk_size, config.max_action_dim}, gen).to(device);
    torch::Tensor cached, uncached;
    const auto sample = time_it(o.repeat, device, [&] { cached = model->sample_actions(obs, noise); });
    add("sample", sample, 0);
    add("sample-uncached", time_it(o.repeat, device, [&] { uncached = sample_uncached(model, obs, noise); }),
        sample.median_s);
    diff = (cached - uncached).abs().max().item<double>();
  }

  print_table(o, device, len, rows, diff);
  if (!o.json_path.empty()) write_json(o, device, rows, diff);
  return rows;
}

}  // namespace fibertune
