// `fibertune sim ...`: the embedded MuJoCo pick-place benchmark. record writes scripted
// demonstrations as a LeRobot v3.0 dataset, bench measures control steps per second, mjcf
// prints the scene. In a build without MuJoCo every subcommand fails with one line saying so.
#include <cstdio>
#include <iostream>
#include <string>
#include <vector>

#include <fmt/format.h>

#include "commands.h"
#include "core/atomic_file.h"
#include "core/error.h"
#include "core/log.h"

#if FIBERTUNE_HAVE_SIM
#include "bench/sim_bench.h"
#include "sim/recorder.h"
#include "sim/scene.h"
#endif

namespace fibertune::cli {

#if FIBERTUNE_HAVE_SIM
namespace {

struct RecordArgs {
  int64_t episodes = 90;
  std::vector<std::string> colors = {"yellow", "orange", "purple"};
  uint64_t seed = 0;
  std::string out;
  int size = 128;
  std::vector<int> distractors = {0};
  std::string layout = "standard";
  double action_noise = 0;
  std::string renderer = "osmesa";
  std::string palette;
  int steps_after_success = 15;
  std::string encoder = "libsvtav1";
  std::string preset;
  std::string cameras = "video";
};

struct MjcfArgs {
  int size = 128;
  int distractors = 0;
  std::string out;
};

void run_record(const RecordArgs& a) {
  sim::RecordOptions o;
  o.episodes = a.episodes;
  o.colors = a.colors;
  o.seed = a.seed;
  o.out = a.out;
  o.env.scene.image_width = o.env.scene.image_height = a.size;
  o.distractor_counts = a.distractors;
  o.env.layout = sim::parse_layout(a.layout);
  o.action_noise_deg = a.action_noise;
  o.env.renderer = sim::parse_gl_backend(a.renderer);
  if (!a.palette.empty()) o.env.palette = sim::parse_palette(a.palette);
  o.steps_after_success = a.steps_after_success;
  o.video.encoder = a.encoder;
  o.video.preset = a.preset;
  o.camera_type = a.cameras == "image" ? FeatureType::kImage : FeatureType::kVideo;
  o.progress = [](int64_t done, int64_t total) {
    fmt::print(stderr, "\rsim record: {}/{} episodes", static_cast<long long>(done), static_cast<long long>(total));
    if (done == total) fmt::print(stderr, "\n");
  };
  const auto s = sim::record_demonstrations(o);
  std::cout << "wrote " << a.out << ": " << s.episodes << " episodes, " << s.frames << " frames (" << s.failed_attempts
            << " failed expert attempts skipped)\n";
}

void run_mjcf(const MjcfArgs& a) {
  sim::SceneOptions o;
  o.image_width = o.image_height = a.size;
  o.num_distractors = a.distractors;
  const std::string xml = sim::build_mjcf(o);
  if (a.out.empty()) {
    std::cout << xml;
  } else {
    write_file_atomically(a.out, xml);
  }
}

}  // namespace

void register_sim(CLI::App& app, Action& action) {
  auto* sim = app.add_subcommand("sim", "The embedded MuJoCo SO-101 pick-place benchmark");
  sim->require_subcommand(1);

  static RecordArgs record;
  auto* r = sim->add_subcommand("record", "Record scripted demonstrations as a LeRobot v3.0 dataset");
  r->add_option("--episodes", record.episodes, "Episodes (colours in turn; the paper's set: 90)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  r->add_option("--colors", record.colors, "Block colours, comma-separated")->delimiter(',')->capture_default_str();
  r->add_option("--seed", record.seed, "Base seed of the episode seeds")->capture_default_str();
  r->add_option("--out", record.out, "Dataset folder to create (must not exist)")->required();
  r->add_option("--size", record.size, "Camera width and height")->capture_default_str();
  r->add_option("--distractors", record.distractors,
                "Distractor cubes (0..4); a list (0,1) takes each count in turn for every colour")
      ->delimiter(',')
      ->capture_default_str();
  r->add_option("--layout", record.layout, "Block and box placement: standard, mirrored or near-box")
      ->capture_default_str();
  r->add_option("--action-noise", record.action_noise,
                "Std in degrees of the noise on the executed joints (the recorded actions stay the expert's)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  r->add_option("--renderer", record.renderer, "osmesa or egl")->capture_default_str();
  r->add_option("--palette", record.palette, "Replace the palette: 'name=r,g,b[,heldout];...' (components in [0, 1])");
  r->add_option("--steps-after-success", record.steps_after_success, "Frames kept after success")
      ->capture_default_str();
  r->add_option("--video-encoder", record.encoder, "FFmpeg encoder")->capture_default_str();
  r->add_option("--video-preset", record.preset, "Encoder preset (libsvtav1: 0..13)");
  r->add_option("--cameras", record.cameras,
                "How cameras are stored: video (LeRobot's default) or image (PNG in the data files, readable "
                "without FFmpeg)")
      ->check(CLI::IsMember({"video", "image"}))
      ->capture_default_str();
  r->callback([&action] { action = [] { run_record(record); }; });

  static SimBenchOptions bench;
  auto* b = sim->add_subcommand("bench", "Control steps per second with both cameras rendered, one core");
  b->add_option("--episodes", bench.episodes, "Expert episodes per configuration")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  b->add_option("--size", bench.image_size, "Camera width and height")->capture_default_str();
  b->add_option("--renderer", bench.renderer, "osmesa or egl")->capture_default_str();
  b->add_option("--trials-per-color", bench.trials_per_color,
                "Also evaluate the expert with this many trials per colour")
      ->capture_default_str();
  b->add_option("--json", bench.json_path, "Also write the results as JSON to this file");
  b->callback([&action] { action = [] { run_sim_bench(bench); }; });

  static MjcfArgs mjcf;
  auto* m = sim->add_subcommand("mjcf", "Print the scene's MJCF (MuJoCo 2.2.2)");
  m->add_option("--size", mjcf.size, "Offscreen buffer width and height")->capture_default_str();
  m->add_option("--distractors", mjcf.distractors, "Distractor cubes (0..4)")->capture_default_str();
  m->add_option("--out", mjcf.out, "Write to this file instead of stdout");
  m->callback([&action] { action = [] { run_mjcf(mjcf); }; });
}

#else

void register_sim(CLI::App& app, Action& action) {
  auto* sim = app.add_subcommand("sim", "The embedded MuJoCo SO-101 pick-place benchmark (not built)");
  sim->allow_extras();
  sim->callback([&action] {
    action = [] {
      fail(
          "'fibertune sim' is not available: the pick-place benchmark was not built (MuJoCo or "
          "the GL headers were not found at configure time; Debian: libmujoco-dev "
          "libosmesa6-dev libegl-dev)");
    };
  });
}

#endif

}  // namespace fibertune::cli
