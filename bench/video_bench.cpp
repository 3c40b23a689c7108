#include "bench/video_bench.h"

#include <torch/torch.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <memory>
#include <sstream>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/atomic_file.h"
#include "core/error.h"
#include "data/image_transforms.h"
#include "io/video/decoder.h"
#include "io/video/writer.h"
#include "nn/runtime.h"

namespace fibertune {
namespace {

namespace fs = std::filesystem;

// PyAV's side: decode every frame of each file to an RGB ndarray, with FFmpeg's automatic
// threading (the same thread budget our decoder uses), after the same untimed pass over the
// first file as ours. Prints {"frames": N, "seconds": S}.
constexpr const char* kPyAvScript = R"(
import json, sys, time
import av

def decode(path):
    frames = 0
    with av.open(path) as container:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        for frame in container.decode(stream):
            frame.to_ndarray(format="rgb24")
            frames += 1
    return frames

decode(sys.argv[1])
start = time.perf_counter()
frames = sum(decode(path) for path in sys.argv[1:])
print(json.dumps({"frames": frames, "seconds": time.perf_counter() - start}))
)";

// A smooth moving pattern (codec-friendly, like a camera view), different per camera.
void synthesize(const fs::path& path, int camera, const VideoBenchOptions& o) {
  video::Writer writer(path, o.size, o.size);
  std::vector<uint8_t> rgb(static_cast<size_t>(o.size) * o.size * 3);
  for (int f = 0; f < o.frames; ++f) {
    const double phase = 0.05 * f + camera;
    for (int y = 0; y < o.size; ++y)
      for (int x = 0; x < o.size; ++x) {
        uint8_t* p = &rgb[(static_cast<size_t>(y) * o.size + x) * 3];
        p[0] = static_cast<uint8_t>(127 + 120 * std::sin(0.03 * x + phase));
        p[1] = static_cast<uint8_t>(127 + 120 * std::sin(0.02 * y - phase));
        p[2] = static_cast<uint8_t>(127 + 120 * std::sin(0.01 * (x + y) + 2 * phase));
      }
    writer.write(rgb);
  }
  writer.close();
}

// Decodes every frame in windows of `batch` and, with `transform`, applies uint8 -> [0, 1] ->
// resize-with-pad -> [-1, 1], as the loader does for pi0.5. Returns frames per second.
double ours(const std::vector<fs::path>& files, const VideoBenchOptions& o, bool transform) {
  int64_t frames = 0;
  double checksum = 0;  // keeps the transforms from being optimised away
  std::chrono::steady_clock::time_point start;
  // The first file is passed twice, the first time untimed: a training loader runs for hours,
  // so first-touch costs (allocator growth, decoder set-up) are not what it is bound by.
  for (size_t pass = 0; pass <= files.size(); ++pass) {
    if (pass == 1) {
      frames = 0;
      start = std::chrono::steady_clock::now();
    }
    const auto& file = files[pass == 0 ? 0 : pass - 1];
    video::Decoder decoder(file);
    const double fps = decoder.info().fps;
    for (int first = 0; first < o.frames; first += o.batch) {
      const int n = std::min(o.batch, o.frames - first);
      std::vector<double> times(static_cast<size_t>(n));
      for (int i = 0; i < n; ++i) times[static_cast<size_t>(i)] = (first + i) / fps;
      auto batch = torch::empty({n, o.size, o.size, 3}, torch::kByte);
      decoder.frames_at(times, {batch.data_ptr<uint8_t>(), static_cast<size_t>(batch.numel())});
      if (transform) {
        const auto images = to_signed_unit(resize_with_pad(uint8_hwc_to_unit_chw(batch), o.target));
        checksum += images[0][0][o.target / 2][o.target / 2].item<double>();
      }
      frames += n;
    }
  }
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  check(std::isfinite(checksum), "video bench: non-finite pixels");
  return static_cast<double>(frames) / seconds;
}

// PyAV's frames per second, or a negative value with `why` set when it cannot run.
double pyav(const std::vector<fs::path>& files, const VideoBenchOptions& o, const fs::path& dir,
            std::string& why) {
  const auto script = dir / "pyav_decode.py";
  write_file_atomically(script, kPyAvScript);
  // Appended piece by piece: GCC 12 warns falsely (-Wstringop-overflow) on " " + std::string.
  std::string command = o.python;
  (command += ' ') += script.string();
  for (const auto& f : files) (command += ' ') += f.string();
  command += " 2>&1";
  std::unique_ptr<FILE, int (*)(FILE*)> pipe(::popen(command.c_str(), "r"), ::pclose);
  if (!pipe) {
    why = "cannot start " + o.python;
    return -1;
  }
  std::string output;
  char buffer[4096];
  while (size_t n = std::fread(buffer, 1, sizeof buffer, pipe.get())) output.append(buffer, n);
  try {
    const auto brace = output.rfind('{');
    if (brace == std::string::npos) throw std::runtime_error("no JSON");
    const auto result = nlohmann::json::parse(output.substr(brace));
    return result.at("frames").get<double>() / result.at("seconds").get<double>();
  } catch (const std::exception&) {
    why = "PyAV did not run (" + o.python + " with Debian's python3-av): " +
          output.substr(0, output.find('\n'));
    return -1;
  }
}

}  // namespace

void run_video_bench(const VideoBenchOptions& o) {
  check(o.cameras > 0 && o.frames > 0 && o.size > 0 && o.target > 0 && o.batch > 0,
        "video bench: cameras, frames, size, target and batch must be positive");
  std::printf("%s\n", runtime_summary().c_str());
  const fs::path dir = fs::temp_directory_path() / ("fibertune_video_bench_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  struct Cleanup {
    fs::path dir;
    ~Cleanup() {
      std::error_code ignored;
      fs::remove_all(dir, ignored);
    }
  } cleanup{dir};

  std::vector<fs::path> files;
  for (int c = 0; c < o.cameras; ++c) {
    files.push_back(dir / ("camera_" + std::to_string(c) + ".mp4"));
    synthesize(files.back(), c, o);
  }
  std::printf("%d cameras x %d frames, %dx%d AV1 (SVT-AV1, CRF 30, GOP 2)\n\n", o.cameras, o.frames,
              o.size, o.size);
  std::string why;
  const double theirs = pyav(files, o, dir, why);
  const double decode_only = ours(files, o, /*transform=*/false);
  const double mine = ours(files, o, /*transform=*/true);
  std::printf("%-44s %10.1f frames/s\n", "fibertune: decode to RGB", decode_only);
  std::printf("%-44s %10.1f frames/s\n", "fibertune: decode + resize-with-pad + [-1, 1]", mine);
  if (theirs > 0) {
    std::printf("%-44s %10.1f frames/s\n", "PyAV: decode to RGB ndarray", theirs);
    std::printf("%-44s %10.2fx\n", "ratio", mine / theirs);
  } else {
    std::printf("PyAV: not measured: %s\n", why.c_str());
  }
  if (!o.json_path.empty()) {
    nlohmann::json json = {{"cameras", o.cameras}, {"frames", o.frames}, {"size", o.size},
                           {"target", o.target}, {"fibertune_decode_fps", decode_only},
                           {"fibertune_fps", mine}};
    if (theirs > 0) {
      json["pyav_fps"] = theirs;
      json["ratio"] = mine / theirs;
    }
    write_file_atomically(o.json_path, json.dump(2) + "\n");
  }
}

}  // namespace fibertune
