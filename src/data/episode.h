// One demonstration held in memory: what every source produces (a LIBERO HDF5 demo, a CALVIN
// episode range, the simulator's recorder, an episode of a LeRobot v2.1 dataset being
// converted) and what the LeRobot v3.0 writer consumes.
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <map>
#include <string>

namespace fibertune {

struct Episode {
  // The task instruction, e.g. "pick up the yellow block and place it in the box".
  std::string task;
  // Per-frame non-visual features by LeRobot key ("observation.state", "action", ...), each
  // [T, ...] with T the episode length, in the dtype the dataset declares (float32 usually).
  std::map<std::string, torch::Tensor> features;
  // Per-frame camera images by LeRobot key ("observation.images.front", ...), each
  // [T, H, W, 3] uint8 RGB, rows top to bottom.
  std::map<std::string, torch::Tensor> cameras;

  // T, the number of frames. Throws fibertune::Error naming the first feature or camera whose
  // leading dimension disagrees with the others, or if the episode has no frames.
  int64_t length() const;
};

}  // namespace fibertune
