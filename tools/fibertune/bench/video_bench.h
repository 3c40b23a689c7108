// `fibertune dataset bench`: the camera pipeline of training, decode + pi0.5 image transforms,
// against PyAV decoding the same files in the same run. Both sides are measured two ways on
// the same cores: one file at a time with FFmpeg's own threading, and as the loader runs,
// worker threads each with a single-threaded decoder (PyAV: Python threads, which it allows
// as it decodes without the GIL). The ratio takes the faster of each side.
#pragma once

#include <filesystem>
#include <string>

namespace fibertune {

struct VideoBenchOptions {
  int cameras = 2;                          // one AV1 file per camera, as a LeRobot dataset has
  int frames = 300;                         // per camera (10 s at 30 fps)
  int size = 256;                           // square frames
  int target = 224;                         // resize-with-pad size
  int batch = 32;                           // frames decoded per frames_at call (an action-chunk-sized window)
  int workers = 0;                          // loader-style worker threads; 0: one per hardware thread
  std::string python = "/usr/bin/python3";  // an interpreter with PyAV (Debian: python3-av)
  std::filesystem::path json_path;
};

void run_video_bench(const VideoBenchOptions& options);

}  // namespace fibertune
