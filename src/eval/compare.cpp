#include "eval/compare.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <tuple>

#include <fmt/format.h>

#include "core/error.h"
#include "core/rng.h"
#include "eval/wilson.h"

namespace fibertune::eval {
namespace {

const std::vector<std::string> kStages = {"contact", "lift", "success"};

bool reached(const TrialResult& t, const std::string& stage) {
  if (stage == "contact") return t.first_step.contact >= 0;
  if (stage == "lift") return t.first_step.lift >= 0;
  if (stage == "success") return t.first_step.success >= 0;
  fail("eval: unknown stage '", stage, "' (known: contact, lift, success)");
}

int64_t count(const StageCounts& c, const std::string& stage) {
  return stage == "contact" ? c.contact : stage == "lift" ? c.lift : c.success;
}

void check_comparable(const std::vector<EvalReport>& reports, const std::vector<std::string>& labels) {
  check(!reports.empty(), "eval compare: no reports");
  check(labels.size() == reports.size(), "eval compare: ", labels.size(), " labels for ", reports.size(), " reports");
  const auto& first = reports.front();
  for (size_t i = 1; i < reports.size(); ++i) {
    const auto& r = reports[i];
    check(r.options.conditions == first.options.conditions && r.options.seed == first.options.seed &&
              r.options.trials_per_condition == first.options.trials_per_condition &&
              r.options.held_out == first.options.held_out,
          "eval compare: '", labels[i], "' was evaluated on other conditions, trials or seeds than '", labels[0],
          "'; only paired evaluations are compared");
  }
}

// P(X <= k) for X ~ Binomial(n, 1/2), summed in log space (n is a trial count, small).
double binomial_half_cdf(int64_t k, int64_t n) {
  double sum = 0;
  for (int64_t i = 0; i <= k; ++i)
    sum += std::exp(std::lgamma(n + 1.0) - std::lgamma(i + 1.0) - std::lgamma(n - i + 1.0) - n * std::log(2.0));
  return sum;
}

std::string difference_line(const PairedDifference& d) {
  return fmt::format("{:+.1f} pp [{:+.1f}, {:+.1f}], McNemar p = {:.3g}{}", 100 * d.difference, 100 * d.interval.lo,
                     100 * d.interval.hi, d.p_value, d.resolved ? "" : ": no difference resolved");
}

}  // namespace

PairedDifference paired_difference(const PairedCounts& c, double z) {
  check(c.pairs >= 1 && c.both + c.only_first + c.only_second + c.neither == c.pairs,
        "eval compare: paired counts must be non-negative and sum to the pairs");
  const double n = static_cast<double>(c.pairs);
  const double p1 = static_cast<double>(c.both + c.only_first) / n,
               p2 = static_cast<double>(c.both + c.only_second) / n;
  const Interval w1 = wilson_interval(c.both + c.only_first, c.pairs, z);
  const Interval w2 = wilson_interval(c.both + c.only_second, c.pairs, z);
  // phi of the 2 x 2 table (0 when a margin is empty). ref: Newcombe 1998, Stat Med 17:2635, method 10.
  const double margins = static_cast<double>(c.both + c.only_first) * static_cast<double>(c.only_second + c.neither) *
                         static_cast<double>(c.both + c.only_second) * static_cast<double>(c.only_first + c.neither);
  const double phi = margins > 0 ? (static_cast<double>(c.both) * static_cast<double>(c.neither) -
                                    static_cast<double>(c.only_first) * static_cast<double>(c.only_second)) /
                                       std::sqrt(margins)
                                 : 0.0;
  const auto spread = [phi](double a, double b) { return std::sqrt(std::max(0.0, a * a - 2 * phi * a * b + b * b)); };
  PairedDifference d;
  d.difference = p2 - p1;
  d.interval = {d.difference - spread(p2 - w2.lo, w1.hi - p1), d.difference + spread(p1 - w1.lo, w2.hi - p2)};
  const int64_t discordant = c.only_first + c.only_second;
  d.p_value =
      discordant == 0 ? 1.0 : std::min(1.0, 2 * binomial_half_cdf(std::min(c.only_first, c.only_second), discordant));
  d.resolved = d.interval.lo > 0 || d.interval.hi < 0;
  return d;
}

std::vector<PairedOutcome> paired_outcomes(const EvalReport& first, const EvalReport& second, const std::string& stage,
                                           const std::vector<std::string>& conditions) {
  std::map<std::tuple<std::string, int64_t, uint64_t>, const TrialResult*> by_key;
  for (const auto& t : second.trials) by_key[{t.condition, t.trial, t.seed}] = &t;
  std::vector<PairedOutcome> out;
  for (const auto& a : first.trials) {
    if (!conditions.empty() && std::find(conditions.begin(), conditions.end(), a.condition) == conditions.end())
      continue;
    const auto it = by_key.find({a.condition, a.trial, a.seed});
    if (it != by_key.end()) out.push_back({reached(a, stage), reached(*it->second, stage)});
  }
  return out;
}

PairedCounts paired_counts(const EvalReport& first, const EvalReport& second, const std::string& stage,
                           const std::vector<std::string>& conditions) {
  PairedCounts out;
  for (const auto& p : paired_outcomes(first, second, stage, conditions)) {
    ++out.pairs;
    if (p.first && p.second)
      ++out.both;
    else if (p.first)
      ++out.only_first;
    else if (p.second)
      ++out.only_second;
    else
      ++out.neither;
  }
  return out;
}

Interval paired_bootstrap_interval(const std::vector<std::vector<PairedOutcome>>& per_seed, int resamples,
                                   uint64_t rng_seed, double level) {
  check(level > 0 && level < 1, "eval compare: bootstrap level must be in (0, 1), got ", level);
  check(resamples >= 100, "eval compare: at least 100 bootstrap resamples, got ", resamples);
  std::vector<std::vector<int>> diffs;  // per seed: second - first per pair, in {-1, 0, 1}
  for (const auto& seed : per_seed) {
    if (seed.empty()) continue;
    auto& d = diffs.emplace_back();
    for (const auto& p : seed) d.push_back(static_cast<int>(p.second) - static_cast<int>(p.first));
  }
  check(!diffs.empty(), "eval compare: no paired trials to bootstrap");
  SplitMix64 rng(derive_key({rng_seed, 0x626f6f74ULL}));  // "boot"
  const auto n_seeds = static_cast<uint64_t>(diffs.size());
  std::vector<double> stats(static_cast<size_t>(resamples));
  for (auto& stat : stats) {
    int64_t sum = 0, pairs = 0;
    for (uint64_t s = 0; s < n_seeds; ++s) {
      const auto& d = diffs[rng.below(n_seeds)];
      for (size_t i = 0; i < d.size(); ++i) sum += d[rng.below(d.size())];
      pairs += static_cast<int64_t>(d.size());
    }
    stat = static_cast<double>(sum) / static_cast<double>(pairs);
  }
  std::sort(stats.begin(), stats.end());
  const auto at = [&](double q) {
    const auto i = static_cast<size_t>(std::clamp(q * static_cast<double>(resamples - 1), 0.0, resamples - 1.0));
    return stats[i];
  };
  return {at((1 - level) / 2), at((1 + level) / 2)};
}

EvalReport pool_reports(const std::vector<EvalReport>& per_seed) {
  check(!per_seed.empty(), "eval compare: no reports to pool");
  EvalReport pooled;
  pooled.policy = per_seed.front().policy;
  pooled.env = per_seed.front().env;
  pooled.options = per_seed.front().options;
  for (const auto& r : per_seed) {
    check(r.options.conditions == pooled.options.conditions && r.options.held_out == pooled.options.held_out,
          "eval compare: pooled reports must share their conditions and held-out set");
    for (const auto& t : r.trials) pooled.add(t);
  }
  pooled.options.trials_per_condition *= static_cast<int>(per_seed.size());
  return pooled;
}

std::string comparison_table(const std::vector<EvalReport>& reports, const std::vector<std::string>& labels) {
  check_comparable(reports, labels);
  const auto& options = reports.front().options;
  const auto is_held_out = [&](const std::string& c) {
    return std::find(options.held_out.begin(), options.held_out.end(), c) != options.held_out.end();
  };
  std::string out;
  for (const auto& stage : kStages) {
    out += (stage == "success" ? "task success" : stage) + "\n";
    out += fmt::format("  {:<12} {:<4}", "condition", "");
    for (const auto& label : labels) out += fmt::format(" {:<28}", label);
    out += "\n";
    const auto row = [&](const std::string& name, const std::string& split, auto&& counts_of) {
      out += fmt::format("  {:<12} {:<4}", name, split);
      for (const auto& r : reports) {
        const StageCounts& c = counts_of(r);
        out += fmt::format(" {:<28}", format_rate(count(c, stage), c.trials));
      }
      out += "\n";
    };
    for (const auto& condition : options.conditions)
      row(condition, is_held_out(condition) ? "OOD" : "ID", [&](const EvalReport& r) -> const StageCounts& {
        static const StageCounts kEmpty;
        const auto it = r.per_condition.find(condition);
        return it == r.per_condition.end() ? kEmpty : it->second;
      });
    const bool split = !options.held_out.empty() && options.held_out.size() < options.conditions.size();
    if (split) {
      row("ID colours", "ID", [](const EvalReport& r) -> const StageCounts& { return r.in_distribution; });
      row("held-out", "OOD", [](const EvalReport& r) -> const StageCounts& { return r.held_out; });
    }
    row("all", "", [](const EvalReport& r) -> const StageCounts& { return r.all; });
    if (reports.size() == 2) {
      const auto p = paired_counts(reports[0], reports[1], stage);
      out += fmt::format("  paired over {} trials: both {}, only {} {}, only {} {}, neither {}\n", p.pairs, p.both,
                         labels[0], p.only_first, labels[1], p.only_second, p.neither);
      if (p.pairs > 0)
        out += "  " + labels[1] + " - " + labels[0] + ": " + difference_line(paired_difference(p)) + "\n";
    }
    out += "\n";
  }
  return out;
}

nlohmann::json comparison_json(const std::vector<EvalReport>& reports, const std::vector<std::string>& labels) {
  check_comparable(reports, labels);
  nlohmann::json j;
  j["labels"] = labels;
  j["reports"] = nlohmann::json::array();
  for (const auto& r : reports) j["reports"].push_back(r.to_json());
  if (reports.size() == 2) {
    for (const auto& stage : kStages) {
      const auto p = paired_counts(reports[0], reports[1], stage);
      j["paired"][stage] = {{"pairs", p.pairs},
                            {"both", p.both},
                            {"only_first", p.only_first},
                            {"only_second", p.only_second},
                            {"neither", p.neither}};
      if (p.pairs == 0) continue;
      const auto d = paired_difference(p);
      j["paired"][stage]["difference"] = d.difference;
      j["paired"][stage]["newcombe95"] = {d.interval.lo, d.interval.hi};
      j["paired"][stage]["mcnemar_p"] = d.p_value;
      j["paired"][stage]["resolved"] = d.resolved;
    }
  }
  return j;
}

}  // namespace fibertune::eval
