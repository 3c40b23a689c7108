#include "data/split.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <map>
#include <set>
#include <string>

#include "core/error.h"
#include "core/rng.h"

namespace fibertune {
namespace {

// episode index -> position in the table.
std::map<int64_t, size_t> index_table(const std::vector<EpisodeRange>& episodes) {
  std::map<int64_t, size_t> table;
  for (size_t i = 0; i < episodes.size(); ++i) {
    check(table.emplace(episodes[i].episode_index, i).second, "episode table: episode ", episodes[i].episode_index,
          " appears twice");
  }
  return table;
}

// Checks an explicit list against the table and returns it sorted.
std::vector<int64_t> checked_list(const std::vector<int64_t>& list, const std::map<int64_t, size_t>& table,
                                  const char* what) {
  std::set<int64_t> seen;
  for (const int64_t e : list) {
    check(table.count(e) > 0, "split: ", what, " names episode ", e, ", which the dataset lacks (", table.size(),
          " episodes",
          table.empty()
              ? ""
              : ", indices " + std::to_string(table.begin()->first) + " to " + std::to_string(table.rbegin()->first),
          ")");
    check(seen.insert(e).second, "split: ", what, " names episode ", e, " twice");
  }
  return {seen.begin(), seen.end()};
}

std::vector<int64_t> complement(const std::map<int64_t, size_t>& table, const std::vector<int64_t>& taken) {
  std::vector<int64_t> rest;
  for (const auto& [e, pos] : table)
    if (!std::binary_search(taken.begin(), taken.end(), e)) rest.push_back(e);
  return rest;
}

}  // namespace

EpisodeSplit split_episodes(const std::vector<EpisodeRange>& episodes, const SplitOptions& options) {
  const auto table = index_table(episodes);
  const bool explicit_lists = !options.train_episodes.empty() || !options.validation_episodes.empty();
  const double f = options.validation_fraction;
  check(std::isfinite(f) && f >= 0 && f < 1, "split: validation_fraction must be in [0, 1), got ", f);
  check(!(explicit_lists && f > 0),
        "split: give either validation_fraction or explicit train/validation episode lists, not both");
  EpisodeSplit split;
  if (explicit_lists) {
    split.train = checked_list(options.train_episodes, table, "train_episodes");
    split.validation = checked_list(options.validation_episodes, table, "validation_episodes");
    if (options.train_episodes.empty()) split.train = complement(table, split.validation);
    if (options.validation_episodes.empty()) split.validation = complement(table, split.train);
    for (const int64_t e : split.validation)
      check(!std::binary_search(split.train.begin(), split.train.end(), e), "split: episode ", e,
            " is in both train_episodes and validation_episodes");
    check(!split.train.empty(), "split: no training episode is left");
    return split;
  }
  std::vector<int64_t> all;
  for (const auto& [e, pos] : table) all.push_back(e);
  if (f == 0) {
    split.train = std::move(all);
    return split;
  }
  const auto n = static_cast<int64_t>(all.size());
  check(n >= 2, "split: validation_fraction ", f, " needs at least 2 episodes, the dataset has ", n);
  const int64_t n_val = std::clamp<int64_t>(std::llround(f * static_cast<double>(n)), 1, n - 1);
  // A fixed permutation of the ascending episode list; its first n_val entries are held out,
  // so the held-out set for a larger fraction contains the one for a smaller fraction.
  SplitMix64 rng(derive_key({options.seed, static_cast<uint64_t>(RngStream::kSplit)}));
  for (int64_t i = n - 1; i > 0; --i) std::swap(all[i], all[rng.below(static_cast<uint64_t>(i) + 1)]);
  split.validation.assign(all.begin(), all.begin() + n_val);
  split.train.assign(all.begin() + n_val, all.end());
  std::sort(split.validation.begin(), split.validation.end());
  std::sort(split.train.begin(), split.train.end());
  return split;
}

std::vector<int64_t> episode_frames(const std::vector<EpisodeRange>& episodes,
                                    const std::vector<int64_t>& episode_indices) {
  const auto table = index_table(episodes);
  std::vector<int64_t> sorted = episode_indices;
  std::sort(sorted.begin(), sorted.end());
  std::vector<int64_t> frames;
  for (const int64_t e : sorted) {
    const auto it = table.find(e);
    check(it != table.end(), "loader: episode ", e, " is not in the dataset");
    const auto& range = episodes[it->second];
    check(range.to >= range.from, "episode table: episode ", e, " has range [", range.from, ", ", range.to, ")");
    for (int64_t i = range.from; i < range.to; ++i) frames.push_back(i);
  }
  return frames;
}

std::vector<int64_t> parse_episode_list(std::string_view text, std::string_view what) {
  constexpr int64_t kMaxRange = 10'000'000;  // a typo like 0:1000000000 is not a list to expand
  std::vector<int64_t> out;
  auto number = [&](std::string_view s) {
    int64_t v = 0;
    const auto* end = s.data() + s.size();
    const auto [ptr, ec] = std::from_chars(s.data(), end, v);
    check(!s.empty() && ec == std::errc() && ptr == end && v >= 0, what, ": '", s,
          "' is not an episode index (expected e.g. \"0:40,45,47:50\")");
    return v;
  };
  size_t start = 0;
  while (start <= text.size()) {
    const size_t comma = std::min(text.find(',', start), text.size());
    std::string_view item = text.substr(start, comma - start);
    while (!item.empty() && item.front() == ' ') item.remove_prefix(1);
    while (!item.empty() && item.back() == ' ') item.remove_suffix(1);
    if (item.empty()) {
      check(text.find_first_not_of(' ') == std::string_view::npos, what, ": empty item in '", text, "'");
      break;  // an empty or blank text is an empty list
    }
    const size_t colon = item.find(':');
    if (colon == std::string_view::npos) {
      out.push_back(number(item));
    } else {
      const int64_t a = number(item.substr(0, colon)), b = number(item.substr(colon + 1));
      check(a < b, what, ": range '", item, "' is empty (a:b means a, ..., b-1)");
      check(b - a <= kMaxRange, what, ": range '", item, "' spans more than ", kMaxRange, " episodes");
      for (int64_t e = a; e < b; ++e) out.push_back(e);
    }
    start = comma + 1;
  }
  return out;
}

}  // namespace fibertune
