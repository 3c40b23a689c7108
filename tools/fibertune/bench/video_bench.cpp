#include "bench/video_bench.h"

#include <torch/torch.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <memory>
#include <thread>
#include <vector>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/temp_dir.h"
#include "data/image_transforms.h"
#include "io/video/decoder.h"
#include "io/video/writer.h"
#include "nn/runtime.h"

namespace fibertune {
namespace {

namespace fs = std::filesystem;

// PyAV's side: decode every frame of each file to an RGB ndarray (what a Python loader gets
// from PyAV), after the same untimed pass over the first file as ours; timed (1) one file at a
// time with FFmpeg's automatic threading and (2) in `workers` Python threads, each decoding
// whole files single-threaded, as our loader's workers do. Prints {"frames": N,
// "sequential_s": S, "threaded_s": T}.
constexpr const char* kPyAvScript = R"(
import json, sys, threading, time
import av

def decode(path, auto_threads):
    frames = 0
    with av.open(path) as container:
        stream = container.streams.video[0]
        if auto_threads:
            stream.thread_type = "AUTO"
        else:
            stream.thread_count = 1
        for frame in container.decode(stream):
            frame.to_ndarray(format="rgb24")
            frames += 1
    return frames

workers, files = int(sys.argv[1]), sys.argv[2:]
decode(files[0], True)
start = time.perf_counter()
frames = sum(decode(path, True) for path in files)
sequential = time.perf_counter() - start

def work(k):
    for path in files[k::workers]:
        decode(path, False)

threads = [threading.Thread(target=work, args=(k,)) for k in range(min(workers, len(files)))]
start = time.perf_counter()
for t in threads:
    t.start()
for t in threads:
    t.join()
threaded = time.perf_counter() - start
print(json.dumps({"frames": frames, "sequential_s": sequential, "threaded_s": threaded}))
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

enum class Transform { kNone, kFused, kLibTorch };

double seconds_since(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

// Decodes every frame in windows of `batch` and applies uint8 -> [0, 1] -> resize-with-pad ->
// [-1, 1], as the loader does for pi0.5: in one pass (pi05_image_preprocess, what the loader
// runs) or as the three LibTorch steps (the reference). One file at a time, the decoder with
// FFmpeg's threading, the transforms on all cores. Returns frames per second.
double ours(const std::vector<fs::path>& files, const VideoBenchOptions& o, Transform transform) {
  int64_t frames = 0;
  double checksum = 0;  // keeps the transforms from being optimised away
  std::chrono::steady_clock::time_point start;
  // A loader fills the same few batch buffers for hours, so the decoded frames and the fused
  // path's output reuse theirs: a fresh 19 MB tensor per window costs a first-touch page fault
  // per 4 KB, more than the transform. The LibTorch reference allocates as it always does.
  auto frames_buffer = torch::empty({o.batch, o.size, o.size, 3}, torch::kByte);
  auto images_buffer = torch::empty({o.batch, 3, o.target, o.target}, torch::kFloat);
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
      auto batch = frames_buffer.slice(0, 0, n);
      decoder.frames_at(times, {batch.data_ptr<uint8_t>(), static_cast<size_t>(batch.numel())});
      if (transform == Transform::kFused) {
        auto images = images_buffer.slice(0, 0, n);
        pi05_image_preprocess(batch, o.target, images);
        checksum += images[0][0][o.target / 2][o.target / 2].item<double>();
      } else if (transform == Transform::kLibTorch) {
        const auto images = to_signed_unit(resize_with_pad(uint8_hwc_to_unit_chw(batch), o.target));
        checksum += images[0][0][o.target / 2][o.target / 2].item<double>();
      }
      frames += n;
    }
  }
  const double seconds = seconds_since(start);
  check(std::isfinite(checksum), "video bench: non-finite pixels");
  return static_cast<double>(frames) / seconds;
}

// As the loader runs (data/loader.cpp): `workers` threads, worker k taking files k, k + workers,
// ... with a single-threaded decoder and the fused transform on its own thread, into its own
// reused buffers. Timed after an untimed warm-up round of the same work. Frames per second.
double ours_workers(const std::vector<fs::path>& files, const VideoBenchOptions& o, int workers, bool transform) {
  const int threads = std::min<int>(workers, static_cast<int>(files.size()));
  std::vector<double> checksums(static_cast<size_t>(threads), 0);
  std::vector<std::string> errors(static_cast<size_t>(threads));
  // Each worker's batch buffers live across both rounds, so the timed one reuses memory the
  // warm-up touched, as a loader's buffers are reused for hours. (Freshly mapped pages fault
  // on first touch, which on a virtual machine can cost more than decoding into them.)
  std::vector<std::vector<uint8_t>> frame_buffers(static_cast<size_t>(threads));
  std::vector<std::vector<float>> image_buffers(static_cast<size_t>(threads));
  for (auto& b : frame_buffers) b.resize(static_cast<size_t>(o.batch) * o.size * o.size * 3);
  for (auto& b : image_buffers) b.resize(static_cast<size_t>(o.batch) * 3 * o.target * o.target);
  const auto work = [&](int k) {
    try {
      std::vector<uint8_t>& frames = frame_buffers[static_cast<size_t>(k)];
      std::vector<float>& images = image_buffers[static_cast<size_t>(k)];
      const size_t in_bytes = static_cast<size_t>(o.size) * o.size * 3;
      const size_t out_floats = static_cast<size_t>(3) * o.target * o.target;
      for (size_t f = static_cast<size_t>(k); f < files.size(); f += static_cast<size_t>(threads)) {
        video::Decoder decoder(files[f], video::DecoderOptions{.threads = 1});
        const double fps = decoder.info().fps;
        for (int first = 0; first < o.frames; first += o.batch) {
          const int n = std::min(o.batch, o.frames - first);
          std::vector<double> times(static_cast<size_t>(n));
          for (int i = 0; i < n; ++i) times[static_cast<size_t>(i)] = (first + i) / fps;
          decoder.frames_at(times, {frames.data(), static_cast<size_t>(n) * in_bytes});
          if (!transform) continue;
          for (int i = 0; i < n; ++i)
            preprocess_uint8_hwc(frames.data() + static_cast<size_t>(i) * in_bytes, o.size, o.size, 3, o.target,
                                 images.data() + static_cast<size_t>(i) * out_floats);
          checksums[static_cast<size_t>(k)] += images[out_floats / 2];
        }
      }
    } catch (const std::exception& e) {
      errors[static_cast<size_t>(k)] = e.what();
    }
  };
  const auto round = [&] {
    std::vector<std::thread> pool;
    for (int k = 0; k < threads; ++k) pool.emplace_back(work, k);
    for (auto& t : pool) t.join();
    for (const auto& e : errors) check(e.empty(), "video bench: ", e);
  };
  round();
  const auto start = std::chrono::steady_clock::now();
  round();
  const double seconds = seconds_since(start);
  for (double c : checksums) check(std::isfinite(c), "video bench: non-finite pixels");
  return static_cast<double>(files.size()) * o.frames / seconds;
}

// The transforms alone on one decoded window of frames: fused (the CPU's best kernel), LibTorch
// and the fused portable kernel alternated in one loop so all see the same machine state;
// microseconds per frame, and the largest difference between fused and LibTorch outputs
// (float rounding, ~1e-6).
struct TransformTimes {
  double fused_us = 0, portable_us = 0, libtorch_us = 0, max_difference = 0;
};

TransformTimes transforms_alone(const fs::path& file, const VideoBenchOptions& o) {
  video::Decoder decoder(file);
  const int n = std::min(o.batch, o.frames);
  std::vector<double> times(static_cast<size_t>(n));
  for (int i = 0; i < n; ++i) times[static_cast<size_t>(i)] = i / decoder.info().fps;
  auto batch = torch::empty({n, o.size, o.size, 3}, torch::kByte);
  decoder.frames_at(times, {batch.data_ptr<uint8_t>(), static_cast<size_t>(batch.numel())});
  const auto reference = [&] { return to_signed_unit(resize_with_pad(uint8_hwc_to_unit_chw(batch), o.target)); };
  TransformTimes t;
  auto fused = pi05_image_preprocess(batch, o.target);
  t.max_difference = (fused - reference()).abs().max().item<double>();
  constexpr int kRounds = 10;
  const ImageKernel kernel = image_kernel();
  for (int round = 0; round < kRounds; ++round) {
    auto t0 = std::chrono::steady_clock::now();
    pi05_image_preprocess(batch, o.target, fused);  // into a reused buffer, as in ours()
    auto t1 = std::chrono::steady_clock::now();
    auto slow = reference();
    auto t2 = std::chrono::steady_clock::now();
    set_image_kernel(ImageKernel::kPortable);
    pi05_image_preprocess(batch, o.target, fused);
    set_image_kernel(kernel);
    auto t3 = std::chrono::steady_clock::now();
    t.fused_us += std::chrono::duration<double, std::micro>(t1 - t0).count();
    t.libtorch_us += std::chrono::duration<double, std::micro>(t2 - t1).count();
    t.portable_us += std::chrono::duration<double, std::micro>(t3 - t2).count();
  }
  t.fused_us /= kRounds * n;
  t.libtorch_us /= kRounds * n;
  t.portable_us /= kRounds * n;
  return t;
}

struct PyAvResult {
  double sequential_fps = -1, threaded_fps = -1;  // negative when PyAV could not run
};

// PyAV's frames per second both ways, or negative values with `why` set when it cannot run.
PyAvResult pyav(const std::vector<fs::path>& files, const VideoBenchOptions& o, int workers, const fs::path& dir,
                std::string& why) {
  const auto script = dir / "pyav_decode.py";
  write_file_atomically(script, kPyAvScript);
  // Appended piece by piece: GCC 12 warns falsely (-Wstringop-overflow) on " " + std::string.
  std::string command = o.python;
  (command += ' ') += script.string();
  (command += ' ') += std::to_string(workers);
  for (const auto& f : files) (command += ' ') += f.string();
  command += " 2>&1";
  std::unique_ptr<FILE, int (*)(FILE*)> pipe(::popen(command.c_str(), "r"), ::pclose);
  if (!pipe) {
    why = "cannot start " + o.python;
    return {};
  }
  std::string output;
  char buffer[4096];
  while (size_t n = std::fread(buffer, 1, sizeof buffer, pipe.get())) output.append(buffer, n);
  try {
    const auto brace = output.rfind('{');
    if (brace == std::string::npos) throw std::runtime_error("no JSON");
    const auto result = nlohmann::json::parse(output.substr(brace));
    const double frames = result.at("frames").get<double>();
    return {frames / result.at("sequential_s").get<double>(), frames / result.at("threaded_s").get<double>()};
  } catch (const std::exception&) {
    why = "PyAV did not run (" + o.python + " with Debian's python3-av): " + output.substr(0, output.find('\n'));
    return {};
  }
}

}  // namespace

void run_video_bench(const VideoBenchOptions& o) {
  check(o.cameras > 0 && o.frames > 0 && o.size > 0 && o.target > 0 && o.batch > 0,
        "video bench: cameras, frames, size, target and batch must be positive");
  fmt::print("{}\n", runtime_summary());
  const TempDir scratch("fibertune_video_bench");
  const fs::path& dir = scratch.path();

  std::vector<fs::path> files;
  for (int c = 0; c < o.cameras; ++c) {
    files.push_back(dir / ("camera_" + std::to_string(c) + ".mp4"));
    synthesize(files.back(), c, o);
  }
  fmt::print("{} cameras x {} frames, {}x{} AV1 (SVT-AV1, CRF 30, GOP 2)\n\n", o.cameras, o.frames, o.size, o.size);
  const int workers = o.workers > 0 ? o.workers : std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
  std::string why;
  const PyAvResult theirs = pyav(files, o, workers, dir, why);
  const double decode_only = ours(files, o, Transform::kNone);
  const double mine = ours(files, o, Transform::kFused);
  const double libtorch = ours(files, o, Transform::kLibTorch);
  const double workers_decode = ours_workers(files, o, workers, /*transform=*/false);
  const double workers_mine = ours_workers(files, o, workers, /*transform=*/true);
  const TransformTimes alone = transforms_alone(files[0], o);
  const auto row = [](const std::string& name, double fps) { fmt::print("  {:<58} {:9.1f} frames/s\n", name, fps); };
  fmt::print("fibertune, one file at a time (FFmpeg threads), batch transforms on all cores:\n");
  row("decode to RGB", decode_only);
  row("decode + resize-with-pad + [-1, 1], fused", mine);
  row("decode + resize-with-pad + [-1, 1], LibTorch (reference)", libtorch);
  fmt::print("fibertune, {} loader workers (a single-threaded decoder each):\n", workers);
  row("decode to RGB", workers_decode);
  row("decode + resize-with-pad + [-1, 1], fused", workers_mine);
  fmt::print("transforms alone, {} frames of {}x{} -> 3x{}x{}, all cores:\n", std::min(o.batch, o.frames), o.size,
             o.size, o.target, o.target);
  fmt::print("  {:<58} {:9.2f} us/frame\n", image_kernel_has_simd() ? "fused (AVX2)" : "fused", alone.fused_us);
  fmt::print("  {:<58} {:9.2f} us/frame\n", "fused, portable C++ kernel", alone.portable_us);
  fmt::print("  {:<58} {:9.2f} us/frame ({:.1f}x; max |difference| {:.1e})\n", "LibTorch", alone.libtorch_us,
             alone.libtorch_us / alone.fused_us, alone.max_difference);
  const double best_ours = std::max(mine, workers_mine);
  const double best_theirs = std::max(theirs.sequential_fps, theirs.threaded_fps);
  if (best_theirs > 0) {
    fmt::print("PyAV, decode to RGB ndarray:\n");
    row("one file at a time, thread_type AUTO", theirs.sequential_fps);
    row(std::to_string(std::min<int>(workers, static_cast<int>(files.size()))) +
            " Python threads, single-threaded decoders",
        theirs.threaded_fps);
    fmt::print("{:<60} {:9.2f}x (decode alone {:.2f}x)\n",
               "ratio, fibertune with transforms / PyAV decode (best of each)", best_ours / best_theirs,
               std::max(decode_only, workers_decode) / best_theirs);
  } else {
    fmt::print("PyAV: not measured: {}\n", why);
  }
  if (!o.json_path.empty()) {
    nlohmann::json json = {{"cameras", o.cameras},
                           {"frames", o.frames},
                           {"size", o.size},
                           {"target", o.target},
                           {"workers", workers},
                           {"fibertune_decode_fps", decode_only},
                           {"fibertune_fps", mine},
                           {"fibertune_libtorch_transforms_fps", libtorch},
                           {"fibertune_workers_decode_fps", workers_decode},
                           {"fibertune_workers_fps", workers_mine},
                           {"fused_transform_us_per_frame", alone.fused_us},
                           {"libtorch_transform_us_per_frame", alone.libtorch_us},
                           {"portable_transform_us_per_frame", alone.portable_us},
                           {"transform_max_abs_difference", alone.max_difference}};
    if (best_theirs > 0) {
      json["pyav_fps"] = theirs.sequential_fps;
      json["pyav_threaded_fps"] = theirs.threaded_fps;
      json["ratio"] = best_ours / best_theirs;
    }
    write_file_atomically(o.json_path, json.dump(2) + "\n");
  }
}

}  // namespace fibertune
