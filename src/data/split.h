// Episode-level train / validation splits. Frames of one episode are strongly correlated, so a
// validation set built from held-out frames of training episodes would measure memorisation;
// whole episodes go to one side or the other.
#pragma once

#include <cstdint>
#include <string_view>
#include <vector>

#include "data/frame_source.h"

namespace fibertune {

struct SplitOptions {
  // Fraction of the episodes held out for validation, in [0, 1). A positive fraction holds out
  // round(fraction * episodes) episodes, at least one, and always leaves one for training.
  double validation_fraction = 0.0;
  // Which episodes the fraction picks: a fixed shuffle of the episode list keyed by this seed.
  // For one seed the held-out sets are nested: a larger fraction only adds episodes.
  uint64_t seed = 0;
  // Explicit episode indices (instead of a fraction). Either list alone takes the other side
  // as every remaining episode; both given may leave episodes unused.
  std::vector<int64_t> train_episodes;
  std::vector<int64_t> validation_episodes;
};

struct EpisodeSplit {
  std::vector<int64_t> train;       // episode indices, ascending
  std::vector<int64_t> validation;  // episode indices, ascending; may be empty
};

// Splits `episodes` (a FrameSource's episode table) as `options` says. Throws fibertune::Error
// on a fraction outside [0, 1), a fraction that leaves no training episode, explicit lists
// combined with a fraction, an episode index the source lacks, a repeated index, or an episode
// on both sides.
EpisodeSplit split_episodes(const std::vector<EpisodeRange>& episodes, const SplitOptions& options);

// The global frame indices of `episode_indices` (ascending episode order, then frame order).
// Throws on an episode index the table lacks.
std::vector<int64_t> episode_frames(const std::vector<EpisodeRange>& episodes,
                                    const std::vector<int64_t>& episode_indices);

// Parses an episode list as a user writes it: comma-separated indices and half-open ranges
// "a:b" (LeRobot's info.json `splits` notation), e.g. "0:40,45,47:50". Throws on anything else,
// naming `what` (the option being parsed). The result keeps the written order.
std::vector<int64_t> parse_episode_list(std::string_view text, std::string_view what);

}  // namespace fibertune
