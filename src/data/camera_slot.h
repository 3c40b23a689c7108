// Which dataset camera fills which image slot of a policy. Torch-free.
#pragma once

#include <string>

namespace fibertune {

// One camera slot of the policy: its name (e.g. pi0.5's "base_0_rgb") and the dataset camera
// key that fills it ("observation.images.front"). An empty key, or a key the dataset lacks,
// makes the slot an empty camera: all -1 with mask false (pi0.5's treatment of missing and
// `empty_cameras` slots).
struct CameraSlot {
  std::string name;
  std::string key;
};

}  // namespace fibertune
