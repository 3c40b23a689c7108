// `fibertune dataset bench`: the camera pipeline of training, decode + pi0.5 image transforms,
// against PyAV decoding the same files in the same run.
#pragma once

#include <filesystem>
#include <string>

namespace fibertune {

struct VideoBenchOptions {
  int cameras = 2;         // one AV1 file per camera, as a LeRobot dataset has
  int frames = 300;        // per camera (10 s at 30 fps)
  int size = 256;          // square frames
  int target = 224;        // resize-with-pad size
  int batch = 32;          // frames decoded per frames_at call (an action-chunk-sized window)
  std::string python = "/usr/bin/python3";  // an interpreter with PyAV (Debian: python3-av)
  std::filesystem::path json_path;
};

void run_video_bench(const VideoBenchOptions& options);

}  // namespace fibertune
