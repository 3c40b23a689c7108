// `fibertune objective eval|bench`: the objective's terms for tensors dumped from any training
// stack, and the production-vs-literal benchmark.
#include <fmt/format.h>
#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <string>
#include <vector>

#include "bench/objective_bench.h"
#include "commands.h"
#include "core/error.h"
#include "diagnostics/similarity.h"
#include "nn/device.h"
#include "nn/tensor_file.h"
#include "objective/alignment.h"
#include "objective/objective.h"
#include "objective/spectral_entropy.h"
#include "tensor_dump.h"

namespace fibertune::cli {
namespace {

struct EvalSettings {
  std::string in, out, variant = "fibertune";
  int repeat = 0;
  std::string device = "cpu";
};

FixedAdapter adapter_from_dump(const TensorDump& dump, int64_t d, int64_t dt, torch::ScalarType dtype,
                               const torch::Device& device) {
  const auto fc1_w = dump.get("in.adapter.fc1.w", {-1, d}, "[h, d]");
  const int64_t h = fc1_w.size(0);
  FixedAdapter adapter(FixedAdapterOptions(d, dt).hidden(h));
  adapter->to(dtype);
  torch::NoGradGuard no_grad;
  adapter->ln->weight.copy_(dump.get("in.adapter.ln.w", {d}, "[d]"));
  adapter->ln->bias.copy_(dump.get("in.adapter.ln.b", {d}, "[d]"));
  adapter->fc1->weight.copy_(fc1_w);
  adapter->fc1->bias.copy_(dump.get("in.adapter.fc1.b", {h}, "[h]"));
  adapter->fc2->weight.copy_(dump.get("in.adapter.fc2.w", {h, h}, "[h, h]"));
  adapter->fc2->bias.copy_(dump.get("in.adapter.fc2.b", {h}, "[h]"));
  adapter->fc3->weight.copy_(dump.get("in.adapter.fc3.w", {dt, h}, "[d_t, h]"));
  adapter->fc3->bias.copy_(dump.get("in.adapter.fc3.b", {dt}, "[d_t]"));
  adapter->to(device);
  return adapter;
}

torch::Tensor grad_of(const torch::Tensor& loss, const torch::Tensor& input) {
  return torch::autograd::grad({loss}, {input}, {}, /*retain_graph=*/true)[0];
}

torch::Tensor scalar(double v, torch::ScalarType dtype) {
  return torch::tensor({v}, torch::TensorOptions().dtype(dtype));
}

void run_eval(const EvalSettings& s) {
  const torch::Device device = parse_device(s.device, "objective eval --device");
  const TensorDump dump(s.in);
  const auto tokens_in = dump.get("in.tokens", {-1, -1, -1}, "[B, T, d]").to(device);
  const int64_t b = tokens_in.size(0), t = tokens_in.size(1), d = tokens_in.size(2);
  check(b * t >= 2, dump.path().string(), ": in.tokens has B*T = ", b * t, " token samples, need at least 2");
  const auto dtype = tokens_in.scalar_type();
  const auto teacher = dump.get("in.teacher", {b, t, -1}, "[B, T, d_t]").to(device, dtype);
  const auto w = dump.get("in.probe_W", {-1, d}, "[k, d]").to(device, dtype);
  const int64_t dt = teacher.size(2);
  if (dump.has("in.actions")) dump.get("in.actions", {b, w.size(0)}, "[B, k]");
  const double eta = dump.metadata_number("eta", kDefaultRidgeEta);
  auto adapter = adapter_from_dump(dump, d, dt, dtype, device);
  const Variant variant = parse_variant(s.variant);
  const auto spec = variant_spec(variant);

  const RidgeFilter filter(w, eta);
  const auto prepared = prepare_teacher(teacher);
  const auto tokens = tokens_in.detach().clone().requires_grad_(true);
  const auto terms = aux_losses(tokens, prepared, &filter, adapter.get(), variant_spec(Variant::kFiberTune));
  const auto full = aux_losses(tokens, prepared, nullptr, adapter.get(), variant_spec(Variant::kFullTokenAlign));
  const auto residual_samples = terms.residual.detach().reshape({b * t, d});
  const auto teacher_samples = teacher.reshape({b * t, dt});

  std::vector<std::pair<std::string, torch::Tensor>> out = {
      {"out.P", filter.explicit_matrix()},
      {"out.residual", terms.residual.detach()},
      {"out.align_loss", terms.align.detach().reshape({1})},
      {"out.rank_loss", terms.rank.detach().reshape({1})},
      {"out.grad_align", grad_of(terms.align, tokens)},
      {"out.grad_rank", grad_of(terms.rank, tokens)},
      {"out.full_token_align_loss", full.align.detach().reshape({1})},
      {"out.grad_full_token_align", grad_of(full.align, tokens)},
      {"out.residual_participation_ratio", scalar(participation_ratio(residual_samples), dtype)},
      {"out.residual_linear_cka", scalar(linear_cka(residual_samples, teacher_samples), dtype)},
  };

  // The variant's weighted auxiliary loss at full coefficients (past warm-up, before decay).
  const AuxSchedule schedule;
  auto weighted_loss = [&](const torch::Tensor& x) {
    const auto l = aux_losses(x, prepared, &filter, adapter.get(), spec);
    auto total = torch::zeros({}, x.options());
    if (spec.align) total = total + schedule.lambda_align * l.align;
    if (spec.rank) total = total + schedule.lambda_rank * l.rank;
    return total;
  };
  if (spec.any()) {
    const auto aux = weighted_loss(tokens);
    out.push_back({"out.aux_loss", aux.detach().reshape({1})});
    out.push_back({"out.grad_aux", grad_of(aux, tokens)});
  }
  save_tensors(s.out, out, {{"variant", std::string(variant_name(variant))}, {"eta", std::to_string(eta)}});

  if (s.repeat > 0) {
    check(spec.any(), "--repeat: the baseline variant has no auxiliary loss to time");
    auto once = [&] {
      const auto x = tokens_in.detach().clone().requires_grad_(true);
      weighted_loss(x).backward();
    };
    once();  // warm-up
    synchronize(device);
    std::vector<double> times;
    for (int i = 0; i < s.repeat; ++i) {
      const auto start = std::chrono::steady_clock::now();
      once();
      synchronize(device);
      times.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
    }
    std::nth_element(times.begin(), times.begin() + times.size() / 2, times.end());
    fmt::print("{{\"median_s\": {:.9g}}}\n", times[times.size() / 2]);
  }
}

}  // namespace

void register_objective(CLI::App& app, Action& action) {
  auto* objective = app.add_subcommand("objective", "The FiberTune objective on dumped tensors");
  objective->require_subcommand(1);

  static EvalSettings eval;
  auto* e = objective->add_subcommand(
      "eval", "Compute every out.* tensor of the objective for a safetensors dump of in.* tensors");
  e->add_option("--in", eval.in, "Input dump (in.tokens, in.teacher, in.probe_W, in.adapter.*)")->required();
  e->add_option("--out", eval.out, "Output safetensors file (written atomically)")->required();
  e->add_option("--variant", eval.variant,
                "Variant whose weighted aux loss is written as out.aux_loss and timed: baseline, "
                "full_token_align, full_token_align_rank, residual_align, residual_rank, fibertune")
      ->capture_default_str();
  e->add_option("--repeat", eval.repeat,
                "Also time forward + backward of the weighted aux loss N times (after one warm-up) "
                "and print {\"median_s\": ...}")
      ->check(CLI::NonNegativeNumber);
  e->add_option("--device", eval.device, "cpu, cuda or cuda:N (outputs are written from the host)")
      ->capture_default_str();
  e->callback([&action] { action = [] { run_eval(eval); }; });

  static ObjectiveBenchOptions bench;
  auto* b =
      objective->add_subcommand("bench", "Time the production path against a literal transcription of the formulas");
  b->add_option("--shapes", bench.shapes, "Shapes to run: pi05, openvla-oft")->delimiter(',')->capture_default_str();
  b->add_option("--repeat", bench.repeat, "Timed repeats per path (median reported)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  b->add_option("--device", bench.device, "cpu, cuda or cuda:N")->capture_default_str();
  b->add_option("--json", bench.json_path, "Also write the results as JSON to this file");
  b->callback([&action] { action = [] { run_objective_bench(bench); }; });
}

}  // namespace fibertune::cli
