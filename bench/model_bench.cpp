#include "bench/model_bench.h"

#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <functional>
#include <nlohmann/json.hpp>

#include "core/atomic_file.h"
#include "core/error.h"
#include "models/configs.h"
#include "models/pi05.h"

namespace fibertune {
namespace {

struct Timing {
  double median_s, min_s;
};

// One untimed warm-up call, then `repeat` timed calls.
Timing time_it(int repeat, const std::function<void()>& fn) {
  fn();
  std::vector<double> s;
  for (int i = 0; i < repeat; ++i) {
    const auto t0 = std::chrono::steady_clock::now();
    fn();
    s.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  }
  std::sort(s.begin(), s.end());
  return {s[s.size() / 2], s.front()};
}

// Euler sampling without the cache: every step reruns the joint prefix + suffix pass. With
// actions = noise = x the training pass's x_t = t x + (1 - t) x is x itself.
torch::Tensor sample_uncached(Pi05& model, const Pi05Observation& obs, const torch::Tensor& noise) {
  torch::NoGradGuard no_grad;
  const int64_t steps = model->config.num_inference_steps, b = noise.size(0);
  const double dt = -1.0 / static_cast<double>(steps);
  auto x = noise;
  for (int64_t i = 0; i < steps; ++i) {
    const auto t = torch::full({b}, 1.0 + static_cast<double>(i) * dt);
    x = x + dt * model->forward_train(obs, x, 0, {false}, {x, t}).v_t;
  }
  return x;
}

}  // namespace

std::vector<ModelBenchRow> run_model_bench(const ModelBenchOptions& o) {
  check(o.batch > 0 && o.cameras > 0 && o.repeat > 0, "model bench: batch, cameras and repeat must be positive");
  const auto config = pi05_config(o.config);
  torch::manual_seed(0);
  Pi05 model(config);
  auto gen = make_generator(0);
  const int64_t b = o.batch, s = config.vision.image_size, len = config.tokenizer_max_length;
  Pi05Observation obs;
  obs.images = torch::rand({b, o.cameras, 3, s, s}, gen) * 2 - 1;
  obs.image_masks = torch::ones({b, o.cameras}, torch::kBool);
  obs.tokens = torch::randint(1, config.language.vocab, {b, len}, gen);
  obs.token_masks = torch::arange(len).lt(len * 3 / 4).unsqueeze(0).expand({b, len}).contiguous();
  const auto actions = torch::randn({b, config.chunk_size, config.max_action_dim}, gen);
  torch::optim::AdamW opt(model->parameters(), torch::optim::AdamWOptions(1e-4));
  const auto train_step = [&] {
    const auto out = model->forward_train(obs, actions, 0, {true}, gen);
    opt.zero_grad();
    out.task_loss.backward();
    opt.step();
  };
  std::vector<ModelBenchRow> rows;
  const auto add = [&](const std::string& name, const Timing& t, double base) {
    rows.push_back({name, t.median_s, t.min_s, base > 0 ? t.median_s / base : 1.0});
  };
  const auto train = time_it(o.repeat, train_step);
  add("train", train, 0);
  model->gradient_checkpointing = true;
  add("train+recompute", time_it(o.repeat, train_step), train.median_s);
  model->gradient_checkpointing = false;

  const auto noise = torch::randn({b, config.chunk_size, config.max_action_dim}, gen);
  torch::Tensor cached, uncached;
  const auto sample = time_it(o.repeat, [&] { cached = model->sample_actions(obs, noise); });
  add("sample", sample, 0);
  add("sample-uncached", time_it(o.repeat, [&] { uncached = sample_uncached(model, obs, noise); }), sample.median_s);
  const double diff = (cached - uncached).abs().max().item<double>();

  std::printf("pi0.5 %s, batch %lld, %d camera%s, %lld prompt slots, %d threads, median of %d\n", o.config.c_str(),
              static_cast<long long>(b), o.cameras, o.cameras == 1 ? "" : "s", static_cast<long long>(len),
              torch::get_num_threads(), o.repeat);
  std::printf("%-16s %12s %12s %8s\n", "row", "median ms", "min ms", "ratio");
  for (const auto& r : rows)
    std::printf("%-16s %12.2f %12.2f %8.2f\n", r.name.c_str(), r.median_s * 1e3, r.min_s * 1e3, r.ratio);
  std::printf("cached vs uncached sampling: max |difference| %.3g\n", diff);
  if (!o.json_path.empty()) {
    nlohmann::json j = {{"config", o.config}, {"batch", b}, {"cameras", o.cameras},
                        {"threads", torch::get_num_threads()}, {"cache_max_abs_diff", diff}};
    for (const auto& r : rows) j["rows"].push_back({{"name", r.name}, {"median_s", r.median_s}, {"min_s", r.min_s}, {"ratio", r.ratio}});
    write_file_atomically(o.json_path, j.dump(2) + "\n");
  }
  return rows;
}

}  // namespace fibertune
