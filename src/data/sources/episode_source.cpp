#include "data/sources/episode_source.h"

#include "core/error.h"

namespace fibertune {

FeatureSpec camera_feature(const std::string& key, int64_t height, int64_t width) {
  FeatureSpec f;
  f.key = key;
  f.type = FeatureType::kVideo;
  f.shape = {height, width, 3};
  f.names = {"height", "width", "channels"};
  return f;
}

FeatureSpec vector_feature(const std::string& key, std::vector<std::string> names) {
  FeatureSpec f;
  f.key = key;
  f.type = FeatureType::kFloat32;
  f.shape = {static_cast<int64_t>(names.size())};
  f.names = std::move(names);
  return f;
}

void check_episode_matches(const Episode& episode, const std::vector<FeatureSpec>& features, const std::string& where) {
  int64_t length = 0;
  try {
    length = episode.length();
  } catch (const Error& e) {
    fail(where, ": ", e.what());
  }
  size_t visual = 0;
  for (const auto& f : features) {
    const auto& map = f.is_visual() ? episode.cameras : episode.features;
    const auto it = map.find(f.key);
    check(it != map.end(), where, ": feature '", f.key, "' is missing");
    std::vector<int64_t> want = {length};
    want.insert(want.end(), f.shape.begin(), f.shape.end());
    check(it->second.sizes().vec() == want, where, ": feature '", f.key, "' has shape ", it->second.sizes(),
          ", expected ", torch::IntArrayRef(want));
    if (f.is_visual()) {
      ++visual;
      check(it->second.scalar_type() == torch::kByte, where, ": camera '", f.key, "' is not uint8");
    } else if (f.type == FeatureType::kFloat32) {
      check(it->second.scalar_type() == torch::kFloat, where, ": feature '", f.key, "' is not float32");
    }
  }
  check(episode.cameras.size() == visual && episode.features.size() == features.size() - visual, where,
        ": holds features that are not declared");
}

}  // namespace fibertune
