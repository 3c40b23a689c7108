#include "bench/radio_bench.h"

#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <functional>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "bench/timing.h"
#include "core/atomic_file.h"
#include "core/error.h"
#include "models/radio.h"
#include "nn/device.h"
#include "nn/runtime.h"

namespace fibertune {
namespace {

using bench::median;
using bench::seconds;

// Matrix-multiply FLOPs (2 per multiply-add) of one encode: patch embedding, then per block
// qkv, q k^T, probs v, the output projection and the MLP. Norms, softmax and GELU are not
// counted: the floor is the GEMM work.
double encode_flops(const RadioOptions& o, int64_t batch, int64_t patches) {
  const double b = batch, n = patches, t = patches + o.num_prefix_tokens(), d = o.width, m = o.mlp_dim;
  const double embed = 2 * b * n * (3.0 * o.patch_size * o.patch_size) * d;
  const double block = 2 * b * (t * d * 3 * d + 2 * t * t * d + t * d * d + 2 * t * d * m);
  return embed + o.depth * block;
}

// GEMM rate at the model's MLP shape, [B T, D] x [D, M], in GFLOP/s.
double gemm_rate(const RadioOptions& o, int64_t rows, int repeat, const torch::Device& device) {
  const auto a = torch::randn({rows, o.width}).to(device);
  const auto w = torch::randn({o.width, o.mlp_dim}).to(device);
  torch::Tensor out = torch::matmul(a, w);  // warm-up
  std::vector<double> times;
  // Enough multiplies per timing that a tiny shape is not all call overhead.
  const int inner = std::max<int>(1, static_cast<int>(2e8 / (2.0 * rows * o.width * o.mlp_dim)));
  for (int r = 0; r < repeat; ++r)
    times.push_back(seconds([&] {
                      for (int i = 0; i < inner; ++i) out = torch::matmul(a, w);
                      synchronize(device);
                    }) /
                    inner);
  return 2.0 * rows * o.width * o.mlp_dim / median(times) / 1e9;
}

}  // namespace

std::vector<RadioBenchRow> run_radio_bench(const RadioBenchOptions& options) {
  check(options.batch >= 1 && options.repeat >= 1 && options.size >= 1,
        "model bench-teacher: --batch, --repeat and --size must be positive");
  const torch::Device device = parse_device(options.device, "model bench-teacher --device");
  std::vector<RadioBenchRow> rows;
  for (const auto& name : options.variants) {
    const auto o = radio_options(name);
    check(options.size % o.patch_size == 0, "model bench-teacher: --size ", options.size, " is not a multiple of ",
          name, "'s patch size ", o.patch_size);
    torch::manual_seed(0);
    Radio radio(o);
    radio->to(device);
    const auto images = torch::rand({options.batch, 3, options.size, options.size}).to(device);
    torch::NoGradGuard no_grad;  // the teacher is frozen
    reset_peak_memory(device);
    radio->encode(images);  // warm-up: first-touch of weights and the allocator
    synchronize(device);
    std::vector<double> times;
    for (int r = 0; r < options.repeat; ++r)
      times.push_back(seconds([&] {
        radio->encode(images);
        synchronize(device);
      }));
    const int64_t patches = radio->num_tokens(options.size, options.size);
    RadioBenchRow row;
    row.variant = name;
    row.batch = options.batch;
    row.size = options.size;
    row.tokens = patches;
    row.encode_s = median(times);
    row.gflop = encode_flops(o, options.batch, patches) / 1e9;
    row.gflops = row.gflop / row.encode_s;
    row.peak_bytes = peak_memory_bytes(device);
    row.gemm_gflops = gemm_rate(o, options.batch * (patches + o.num_prefix_tokens()), options.repeat, device);
    row.floor_s = row.gflop / row.gemm_gflops;
    row.over_floor = row.encode_s / row.floor_s;
    rows.push_back(row);
  }

  fmt::print("RADIO teacher encode on {}, {} x {}, batch {}, median of {} ({}); peak memory: {}\n", device.str(),
             options.size, options.size, options.batch, options.repeat, runtime_summary(), memory_source(device));
  fmt::print("{:<11} {:>7} {:>10} {:>9} {:>9} {:>10} {:>10} {:>8} {:>9}\n", "variant", "tokens", "encode_ms", "GFLOP",
             "GFLOP/s", "GEMM_GF/s", "floor_ms", "x_floor", "peak_MiB");
  for (const auto& r : rows)
    fmt::print("{:<11} {:7} {:10.2f} {:9.3f} {:9.1f} {:10.1f} {:10.2f} {:8.2f} {:>9}\n", r.variant, r.tokens,
               r.encode_s * 1e3, r.gflop, r.gflops, r.gemm_gflops, r.floor_s * 1e3, r.over_floor,
               bench::peak_mib(r.peak_bytes));
  for (size_t i = 1; i < rows.size(); ++i)
    fmt::print("{} / {} encode time: {:.1f}x\n", rows[i].variant, rows[0].variant, rows[i].encode_s / rows[0].encode_s);

  if (!options.json_path.empty()) {
    nlohmann::ordered_json j = nlohmann::ordered_json::array();
    for (const auto& r : rows)
      j.push_back(
          {{"variant", r.variant},
           {"batch", r.batch},
           {"size", r.size},
           {"tokens", r.tokens},
           {"encode_s", r.encode_s},
           {"gflop", r.gflop},
           {"gflops", r.gflops},
           {"gemm_gflops", r.gemm_gflops},
           {"floor_s", r.floor_s},
           {"over_floor", r.over_floor},
           {"device", device.str()},
           {"peak_bytes", r.peak_bytes ? nlohmann::ordered_json(*r.peak_bytes) : nlohmann::ordered_json(nullptr)}});
    write_file_atomically(options.json_path, j.dump(2) + "\n");
  }
  return rows;
}

}  // namespace fibertune
