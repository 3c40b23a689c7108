#include "data/episode.h"

#include "core/error.h"

namespace fibertune {

int64_t Episode::length() const {
  int64_t frames = -1;
  std::string first;
  auto visit = [&](const std::string& key, const torch::Tensor& t) {
    check(t.defined() && t.dim() >= 1, "episode feature '", key, "' has no frame dimension");
    if (frames < 0) {
      frames = t.size(0);
      first = key;
    }
    check(t.size(0) == frames, "episode feature '", key, "' has ", t.size(0), " frames but '", first, "' has ", frames);
  };
  for (const auto& [key, t] : features) visit(key, t);
  for (const auto& [key, t] : cameras) visit(key, t);
  check(frames > 0, "episode has no frames");
  return frames;
}

}  // namespace fibertune
