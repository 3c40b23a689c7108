#include "data/sources/lerobot_v21.h"

#include <algorithm>

#include "core/error.h"

namespace fibertune {

LeRobotV21Source::LeRobotV21Source(const std::filesystem::path& root) : dataset_(LeRobotDataset::open(root)) {
  const auto defaults = default_frame_features();
  for (const auto& f : dataset_->info().features) {
    const bool is_default =
        std::any_of(defaults.begin(), defaults.end(), [&](const FeatureSpec& d) { return d.key == f.key; });
    if (is_default) continue;
    FeatureSpec copy = f;
    if (copy.type == FeatureType::kVideo) copy.info = nullptr;  // the writer describes its own encoding
    features_.push_back(std::move(copy));
  }
}

int64_t LeRobotV21Source::num_episodes() const { return dataset_->num_episodes(); }
double LeRobotV21Source::fps() const { return dataset_->info().fps; }
std::string LeRobotV21Source::robot_type() const { return dataset_->info().robot_type; }

std::string LeRobotV21Source::describe(int64_t i) const {
  check(i >= 0 && i < num_episodes(), dataset_->root().string(), ": episode position ", i, " out of range (",
        num_episodes(), " episodes)");
  return dataset_->root().string() + ": episode " +
         std::to_string(dataset_->episodes()[static_cast<size_t>(i)].episode_index);
}

Episode LeRobotV21Source::read_episode(int64_t i) const {
  const std::string where = describe(i);
  Episode episode = dataset_->read_episode(dataset_->episodes()[static_cast<size_t>(i)].episode_index);
  check(!episode.task.empty(), where, ": has no task");
  return episode;
}

}  // namespace fibertune
