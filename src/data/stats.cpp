#include "data/stats.h"

#include <fstream>

#include <nlohmann/json.hpp>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/json_file.h"

namespace fibertune {
namespace {

using Json = nlohmann::json;

constexpr double kQuantiles[] = {0.01, 0.10, 0.50, 0.90, 0.99};
const char* const kQuantileNames[] = {"q01", "q10", "q50", "q90", "q99"};

// [N, D] -> [N, D]; [N, C, H, W] -> [N * H * W, C] (per-channel statistics).
torch::Tensor as_rows(const torch::Tensor& samples) {
  check(samples.dim() == 2 || samples.dim() == 4, "stats: expected samples [N, D] or [N, C, H, W], got ",
        samples.sizes());
  check(samples.size(0) > 0, "stats: no samples");
  const auto x = samples.to(torch::kDouble);
  if (x.dim() == 2) return x;
  return x.permute({0, 2, 3, 1}).reshape({-1, x.size(1)});
}

// Statistic [D] back to the feature's layout: [C, 1, 1] for images.
torch::Tensor shaped(const torch::Tensor& stat, int64_t sample_dims) {
  return sample_dims == 4 ? stat.reshape({-1, 1, 1}) : stat;
}

}  // namespace

torch::Tensor stat_tensor(const json::NumberArray& array) {
  return torch::tensor(array.values, torch::kDouble).reshape(array.shape);
}

torch::Tensor stat_tensor_from_json(const Json& value, const std::string& where) {
  return stat_tensor(json::number_array(value, where));
}

Json stat_tensor_to_json(const torch::Tensor& t) {
  const auto x = t.to(torch::kDouble).contiguous();
  if (x.dim() == 0) return x.item<double>();
  Json out = Json::array();
  for (int64_t i = 0; i < x.size(0); ++i) out.push_back(stat_tensor_to_json(x[i]));
  return out;
}

torch::Tensor& stat_by_name(FeatureStats& s, const std::string& name) {
  if (name == "min") return s.min;
  if (name == "max") return s.max;
  if (name == "mean") return s.mean;
  if (name == "std") return s.std;
  if (name == "count") return s.count;
  if (name == "q01") return s.q01;
  if (name == "q10") return s.q10;
  if (name == "q50") return s.q50;
  if (name == "q90") return s.q90;
  if (name == "q99") return s.q99;
  fail("unknown statistic '", name, "'");
}

const torch::Tensor& stat_by_name(const FeatureStats& s, const std::string& name) {
  return stat_by_name(const_cast<FeatureStats&>(s), name);
}

FeatureStats compute_stats(const torch::Tensor& samples) {
  const auto x = as_rows(samples);
  const int64_t dims = samples.dim();
  FeatureStats s;
  s.min = shaped(std::get<0>(x.min(0)), dims);
  s.max = shaped(std::get<0>(x.max(0)), dims);
  s.mean = shaped(x.mean(0), dims);
  s.std = shaped(x.std(0, /*unbiased=*/false), dims);
  s.count = torch::tensor({samples.size(0)}, torch::kDouble);
  const auto levels = torch::tensor(std::vector<double>(std::begin(kQuantiles), std::end(kQuantiles)), torch::kDouble);
  const auto q = torch::quantile(x, levels, /*dim=*/0);  // [5, D], linear interpolation
  for (size_t i = 0; i < std::size(kQuantileNames); ++i)
    stat_by_name(s, kQuantileNames[i]) = shaped(q[static_cast<int64_t>(i)], dims);
  return s;
}

FeatureStats aggregate_stats(const std::vector<FeatureStats>& parts) {
  check(!parts.empty(), "aggregate stats: no parts");
  for (const auto& p : parts)
    check(p.count.defined() && p.mean.defined() && p.std.defined() && p.min.defined() && p.max.defined(),
          "aggregate stats: every part needs min, max, mean, std and count");
  torch::Tensor total = torch::zeros({1}, torch::kDouble);
  for (const auto& p : parts) total = total + p.count;
  FeatureStats out = parts.front();
  out.count = total;
  torch::Tensor mean = torch::zeros_like(parts.front().mean);
  for (const auto& p : parts) mean = mean + p.mean * (p.count / total);
  // Pooled variance: sum_i n_i (std_i^2 + (mean_i - mean)^2) / n.
  torch::Tensor var = torch::zeros_like(mean);
  for (const auto& p : parts) var = var + (p.std.pow(2) + (p.mean - mean).pow(2)) * (p.count / total);
  out.mean = mean;
  out.std = var.sqrt();
  for (size_t i = 1; i < parts.size(); ++i) {
    out.min = torch::minimum(out.min, parts[i].min);
    out.max = torch::maximum(out.max, parts[i].max);
  }
  for (const char* name : kQuantileNames) {
    const std::string key = name;
    bool all = true;
    for (const auto& p : parts) all = all && stat_by_name(p, key).defined();
    if (!all) {
      stat_by_name(out, key) = torch::Tensor();
      continue;
    }
    torch::Tensor q = torch::zeros_like(stat_by_name(parts.front(), key));
    for (const auto& p : parts) q = q + stat_by_name(p, key) * (p.count / total);
    stat_by_name(out, key) = q;
  }
  return out;
}

StatsTable read_stats_json(const std::filesystem::path& path) {
  const Json root = read_json_file(path);
  check(root.is_object(), path.string(), ": expected an object of features");
  StatsTable table;
  for (const auto& [feature, entry] : root.items()) {
    check(entry.is_object(), path.string(), ": feature '", feature, "' is not an object");
    FeatureStats stats;
    for (const auto& name : stat_names()) {
      const auto it = entry.find(name);
      if (it == entry.end()) continue;
      stat_by_name(stats, name) = stat_tensor_from_json(*it, path.string() + ": '" + feature + "' " + name);
    }
    table.emplace(feature, std::move(stats));
  }
  return table;
}

void write_stats_json(const std::filesystem::path& path, const StatsTable& stats) {
  Json root = Json::object();
  for (const auto& [feature, s] : stats) {
    Json entry = Json::object();
    for (const auto& name : stat_names()) {
      const auto& t = stat_by_name(s, name);
      if (t.defined()) entry[name] = stat_tensor_to_json(t);
    }
    root[feature] = std::move(entry);
  }
  write_file_atomically(path, root.dump(4) + "\n");
}

}  // namespace fibertune
