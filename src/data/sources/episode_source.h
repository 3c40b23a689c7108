// The seam between on-disk demonstration formats (LIBERO HDF5, CALVIN npz folders, LeRobot
// v2.1) and `fibertune dataset convert`: a finite sequence of episodes, read one at a time,
// whose features are known before any episode is read.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "data/episode.h"
#include "data/lerobot/info.h"

namespace fibertune {

class EpisodeSource {
 public:
  virtual ~EpisodeSource() = default;

  virtual int64_t num_episodes() const = 0;
  // What every episode holds, in LeRobot terms: non-visual features with their per-frame
  // shape ([D]) and dtype, cameras as kVideo [H, W, 3]. The LeRobot writer takes this list.
  virtual const std::vector<FeatureSpec>& features() const = 0;
  // The frame rate the data was recorded at, as the source knows it (a default for --fps).
  virtual double fps() const = 0;
  // LeRobot's robot_type, e.g. "panda".
  virtual std::string robot_type() const = 0;
  // Where episode i comes from ("FILE: data/demo_3", "DIR: frames [100, 164]"), for logs.
  virtual std::string describe(int64_t i) const = 0;
  // Episode i (0 <= i < num_episodes()) in memory, matching features(). Throws
  // fibertune::Error naming the file and object or key on anything unreadable or mismatched.
  virtual Episode read_episode(int64_t i) const = 0;
};

// A camera feature as sources declare it: kVideo, [height, width, 3].
FeatureSpec camera_feature(const std::string& key, int64_t height, int64_t width);

// A float32 vector feature [names.size()] with element names.
FeatureSpec vector_feature(const std::string& key, std::vector<std::string> names);

// Checks that `episode` holds exactly `features` with their per-frame shapes and dtypes, all
// of one length; throws "WHERE: feature 'K' ..." naming the first mismatch.
void check_episode_matches(const Episode& episode, const std::vector<FeatureSpec>& features, const std::string& where);

}  // namespace fibertune
