#include "data/delta_actions.h"

#include <algorithm>

#include "core/error.h"
#include "data/stats.h"

namespace fibertune {
namespace {

// Offsets gathered for the statistics at most: every k-th frame is used past this, so that a
// LIBERO-sized dataset (273k frames x 50 actions) costs a bounded, deterministic pass.
constexpr int64_t kMaxStatSamples = 4'000'000;

torch::Tensor state_in_dims(const torch::Tensor& like, const torch::Tensor& state, const std::vector<int64_t>& dims,
                            bool chunked) {
  // [..., Da] zeros with the state in `dims`; unsqueezed over the chunk axis when there is one.
  std::vector<int64_t> shape = state.sizes().vec();
  shape.back() = like.size(-1);
  auto offset = torch::zeros(shape, like.options());
  const auto s = state.to(like.scalar_type());
  for (const int64_t j : dims) offset.select(-1, j).copy_(s.select(-1, j));
  return chunked ? offset.unsqueeze(-2) : offset;
}

}  // namespace

torch::Tensor to_delta_actions(const torch::Tensor& actions, const torch::Tensor& state,
                               const std::vector<int64_t>& dims) {
  if (dims.empty()) return actions;
  return actions - state_in_dims(actions, state, dims, actions.dim() > state.dim());
}

torch::Tensor to_absolute_actions(const torch::Tensor& deltas, const torch::Tensor& state,
                                  const std::vector<int64_t>& dims) {
  if (dims.empty()) return deltas;
  return deltas + state_in_dims(deltas, state, dims, deltas.dim() > state.dim());
}

FeatureStats delta_action_stats(const FrameSource& source, const std::vector<int64_t>& episodes,
                                const std::string& state_key, const std::string& action_key, int64_t horizon,
                                const std::vector<int64_t>& dims) {
  check(horizon >= 1, "delta action statistics: horizon must be >= 1, got ", horizon);
  std::vector<EpisodeRange> ranges;
  for (const auto& e : source.episodes())
    if (episodes.empty() || std::find(episodes.begin(), episodes.end(), e.episode_index) != episodes.end())
      ranges.push_back(e);
  int64_t frames = 0;
  for (const auto& r : ranges) frames += r.to - r.from;
  check(frames > 0, "delta action statistics: the selected episodes hold no frames");
  const int64_t stride = std::max<int64_t>(1, frames * horizon / kMaxStatSamples + 1);

  DeltaIndices deltas;
  for (int64_t i = 0; i < horizon; ++i) deltas[action_key].push_back(i);
  std::vector<torch::Tensor> parts;
  for (const auto& r : ranges) {
    for (int64_t index = r.from; index < r.to; index += stride) {
      const FrameSample s = source.get(index, deltas, {});
      const auto st = s.features.find(state_key), ac = s.features.find(action_key);
      const auto pad = s.is_pad.find(action_key + "_is_pad");
      check(st != s.features.end() && ac != s.features.end() && pad != s.is_pad.end(),
            "delta action statistics: frame ", index, " has no '", state_key, "' or '", action_key, "'");
      const auto state = st->second.to(torch::kDouble);
      const auto actions = ac->second.to(torch::kDouble);  // [H, Da]
      if (parts.empty()) check_delta_dims(dims, actions.size(-1), state.size(-1), "data.delta_action_dims");
      const auto inside = pad->second.reshape({-1}).to(torch::kBool).logical_not();
      parts.push_back(to_delta_actions(actions, state, dims).index({inside}));
    }
  }
  return compute_stats(torch::cat(parts));
}

}  // namespace fibertune
