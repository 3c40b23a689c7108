// `fibertune demo pretrain`: regenerates the embedded benchmark's pretrained assets, the tiny
// teacher and the base policy that `fibertune demo` fine-tunes (assets/README.md). Run rarely:
// the full run takes hours on 2 cores. Every stage resumes (a finished stage is skipped), and
// every number it produces is written next to its output.
//
//   DIR/teacher/radio_tiny_sim.safetensors, training.json, teacher.json (probes)   stage "teacher"
//   DIR/source/                                           stage "source" (LeRobot v3.0)
//   DIR/base_config.toml, DIR/runs/base/                   stage "base"
//   DIR/eval/base_distractors_{0,1}/eval.json              stage "eval"
//   DIR/pretrain.json                                      what each stage measured, its wall time
//   ASSETS/ (default DIR/assets)                           the shippable files, after all stages
#include <algorithm>
#include <chrono>
#include <filesystem>
#include <iostream>
#include <string>
#include <vector>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "commands.h"
#include "core/atomic_file.h"
#include "core/error.h"
#include "demo_config.h"

#if FIBERTUNE_HAVE_SIM
#include "demo_stages.h"
#include "pretrain/teacher_pretrain.h"
#endif

namespace fibertune::cli {
namespace {

struct PretrainArgs {
  std::string out = "fibertune-pretrain";
  std::string assets;  // empty: DIR/assets
  std::vector<std::string> stages = {"teacher", "source", "base", "eval"};
  bool quick = false;
  std::string renderer = "osmesa";
};

#if FIBERTUNE_HAVE_SIM
namespace fs = std::filesystem;

// The recipe. Changing any of it changes the assets: record the change in assets/README.md.
struct Recipe {
  // Teacher: labelled renders of every colour, layout and 0-2 distractors.
  int64_t teacher_scenes = 4096, teacher_held_out = 1024;
  uint64_t teacher_scene_seed = 1, teacher_held_out_seed = 2;
  int64_t teacher_steps = 4000, teacher_batch = 64;
  // Source mixture: every colour, with and without a distractor, standard layout, DART noise.
  int64_t source_episodes = 640;
  uint64_t source_seed = 100;
  double source_noise_deg = 1.5;
  std::vector<int> source_distractors = {0, 1};
  int64_t base_steps = 0;  // 0: the config's
  // Base evaluation: paired trials of every colour at each distractor count.
  int eval_trials = 10;
  uint64_t eval_seed = 200;
};

Recipe recipe_for(bool quick) {
  Recipe r;
  if (!quick) return r;
  r.teacher_scenes = 128;
  r.teacher_held_out = 64;
  r.teacher_steps = 10;
  r.teacher_batch = 16;
  r.source_episodes = 8;
  r.base_steps = 10;
  r.eval_trials = 1;
  return r;
}

bool wants(const PretrainArgs& a, const std::string& stage) {
  return std::find(a.stages.begin(), a.stages.end(), stage) != a.stages.end();
}

nlohmann::json probe_json(const pretrain::TeacherProbe& p) {
  return {{"color_accuracy", p.color_accuracy},
          {"color_chance", p.color_chance},
          {"position_rmse_cm", p.position_rmse_cm},
          {"position_spread_cm", p.position_spread_cm},
          {"scenes", p.scenes}};
}

pretrain::SceneSet render_scenes(const PretrainArgs& a, int64_t scenes, uint64_t seed, const std::string& what) {
  pretrain::SceneSetOptions so;
  so.renderer = sim::parse_gl_backend(a.renderer);
  so.scenes = scenes;
  so.seed = seed;
  so.progress = demo::progress_line("rendering " + what + " scene");
  return pretrain::render_scene_set(so);
}

// Two resumable steps: training (the weights and training.json), then the probes on held-out
// scenes (teacher.json), which a rerun redoes alone when only they are missing.
nlohmann::json teacher_stage(const PretrainArgs& a, const Recipe& r, const fs::path& dir) {
  const auto weights = dir / "radio_tiny_sim.safetensors";
  if (fs::exists(dir / "teacher.json")) {
    std::cout << "demo pretrain: reusing the teacher in " << weights.string() << "\n";
    return demo::read_json_or_empty(dir / "teacher.json");
  }
  pretrain::TeacherPretrainOptions to;
  to.steps = r.teacher_steps;
  to.batch_size = r.teacher_batch;
  const auto held_out = render_scenes(a, r.teacher_held_out, r.teacher_held_out_seed, "held-out");
  if (!fs::exists(dir / "training.json")) {
    const auto start = std::chrono::steady_clock::now();
    const auto train_set = render_scenes(a, r.teacher_scenes, r.teacher_scene_seed, "teacher");
    to.log = [](int64_t step, double loss) {
      fmt::print("demo pretrain: teacher step {} loss {:.4f}\n", static_cast<long long>(step), loss);
    };
    auto trained = pretrain::pretrain_teacher(train_set, held_out, to);
    const nlohmann::json training = {{"architecture", to.architecture},
                                     {"scenes",
                                      {{"train", r.teacher_scenes},
                                       {"held_out", r.teacher_held_out},
                                       {"train_seed", r.teacher_scene_seed},
                                       {"held_out_seed", r.teacher_held_out_seed},
                                       {"classes", train_set.num_classes},
                                       {"colors", train_set.colors}}},
                                     {"steps", to.steps},
                                     {"batch_size", to.batch_size},
                                     {"lr", to.lr},
                                     {"final_loss", trained.final_loss},
                                     {"held_out_patch_accuracy", trained.patch_accuracy},
                                     {"held_out_block_patch_color_accuracy", trained.block_patch_accuracy},
                                     {"held_out_block_patches", trained.block_patches},
                                     {"seconds", demo::seconds_since(start)}};
    fs::create_directories(dir);
    pretrain::save_teacher(trained.teacher, weights,
                           {{"fibertune.asset", "radio-tiny pretrained on the embedded pick-place scene"}});
    write_file_atomically(dir / "training.json", training.dump(2) + "\n");
  }
  auto teacher = load_radio(weights, radio_options(to.architecture));
  auto initial = pretrain::initial_teacher(to.architecture, to.init_seed);
  const auto after = pretrain::probe_teacher(teacher, held_out);
  const auto before = pretrain::probe_teacher(initial, held_out);
  nlohmann::json j = demo::read_json_or_empty(dir / "training.json");
  j["weights"] = weights.filename().string();
  j["probe_pretrained"] = probe_json(after);
  j["probe_random_init"] = probe_json(before);
  write_file_atomically(dir / "teacher.json", j.dump(2) + "\n");
  fmt::print(
      "demo pretrain: teacher colour probe {:.3f} (chance {:.3f}; random init {:.3f}), block position RMSE {:.2f} cm "
      "(spread {:.2f}; random init {:.2f})\n",
      after.color_accuracy, after.color_chance, before.color_accuracy, after.position_rmse_cm, after.position_spread_cm,
      before.position_rmse_cm);
  return j;
}

sim::RecordOptions source_options(const PretrainArgs& a, const Recipe& r, const fs::path& out) {
  sim::RecordOptions o;
  o.episodes = r.source_episodes;
  o.colors = demo::palette_names();
  o.seed = r.source_seed;
  o.out = out;
  o.distractor_counts = r.source_distractors;
  o.action_noise_deg = r.source_noise_deg;
  o.env.renderer = sim::parse_gl_backend(a.renderer);
  return o;
}

std::vector<std::string> base_overrides(const Recipe& r, const fs::path& dir) {
  std::vector<std::string> o = {"train.output_dir=\"" + (dir / "runs" / "base").string() + "\"",
                                "data.dataset=\"" + (dir / "source").string() + "\""};
  if (r.base_steps > 0) {
    o.push_back("train.steps=" + std::to_string(r.base_steps));
    o.push_back("schedule.decay_steps=" + std::to_string(r.base_steps));
    o.push_back("schedule.warmup_steps=1");
    o.push_back("train.val_every=0");
  }
  return o;
}

// The base on its own source task, every colour, at each distractor count: one single-thread
// child process per count, side by side.
nlohmann::json eval_stage(const PretrainArgs& a, const Recipe& r, const fs::path& checkpoint, const fs::path& dir) {
  const auto folder = [&](int n) { return dir / ("base_distractors_" + std::to_string(n)); };
  std::vector<demo::Child> children;
  const std::string colors = demo::comma_joined(demo::palette_names());
  for (int n : r.source_distractors) {
    if (fs::exists(folder(n) / "eval.json")) continue;
    fs::create_directories(folder(n));
    std::vector<std::string> args = {"--threads",
                                     "1",
                                     "eval",
                                     "--checkpoint",
                                     checkpoint.string(),
                                     "--trials-per-color",
                                     std::to_string(r.eval_trials),
                                     "--colors",
                                     colors,
                                     "--held-out",
                                     "",
                                     "--distractors",
                                     std::to_string(n),
                                     "--seed",
                                     std::to_string(r.eval_seed),
                                     "--renderer",
                                     a.renderer,
                                     "--out",
                                     folder(n).string()};
    for (auto& arg : demo::execution_args()) args.push_back(std::move(arg));
    children.push_back(
        {"evaluating the base with " + std::to_string(n) + " distractor(s)", std::move(args), folder(n) / "eval.log"});
  }
  if (!children.empty()) demo::run_parallel(children);
  nlohmann::json out = nlohmann::json::object();
  for (int n : r.source_distractors) {
    const auto report = demo::read_json_or_empty(folder(n) / "eval.json");
    out["distractors_" + std::to_string(n)] = {
        {"all", report["all"]}, {"per_condition", report["per_condition"]}, {"seconds", report["timing"]["seconds"]}};
    std::cout << "demo pretrain: the base with " << n << " distractor(s):\n"
              << eval::EvalReport::from_json(report, (folder(n) / "eval.json").string()).table();
  }
  return out;
}

void copy_tree(const fs::path& from, const fs::path& to) {
  fs::create_directories(to);
  for (const auto& e : fs::directory_iterator(from))
    fs::copy_file(e.path(), to / e.path().filename(), fs::copy_options::overwrite_existing);
}

void run_pretrain(const PretrainArgs& a) {
  for (const auto& s : a.stages)
    check(s == "teacher" || s == "source" || s == "base" || s == "eval", "demo pretrain: unknown stage '", s,
          "' (known: teacher, source, base, eval)");
  const Recipe r = recipe_for(a.quick);
  const fs::path dir = a.out;
  fs::create_directories(dir);
  // Stages may run as separate processes at once (--stages teacher beside --stages source):
  // each save merges its key into the file as it is now.
  const auto summary_path = dir / "pretrain.json";
  nlohmann::json summary = demo::read_json_or_empty(summary_path);
  const auto save = [&](const std::string& key) {
    auto current = demo::read_json_or_empty(summary_path);
    current["quick"] = a.quick;
    current[key] = summary[key];
    write_file_atomically(summary_path, current.dump(2) + "\n");
    summary = current;
  };

  if (wants(a, "teacher")) {
    summary["teacher"] = teacher_stage(a, r, dir / "teacher");
    save("teacher");
  }
  if (wants(a, "source")) {
    const auto start = std::chrono::steady_clock::now();
    const bool fresh = !fs::exists(dir / "source" / "meta" / "info.json");
    demo::record_stage(source_options(a, r, dir / "source"));
    if (fresh) {
      summary["source"] = {{"episodes", r.source_episodes}, {"seconds", demo::seconds_since(start)}};
      save("source");
    }
  }
  fs::path checkpoint;
  if (wants(a, "base")) {
    const auto config = dir / "base_config.toml";
    if (!fs::exists(config)) write_file_atomically(config, kBaseConfigToml);
    const auto start = std::chrono::steady_clock::now();
    const auto result = demo::train_stage(config, base_overrides(r, dir), "the base");
    checkpoint = result.last_checkpoint;
    auto& base = summary["base"];
    if (!base.is_object()) base = nlohmann::json::object();
    base["steps"] = result.steps_done;
    // Wall time of the calls that trained (a resumed run adds up; a finished one adds nothing).
    if (result.steps_done > result.resumed_from)
      base["seconds"] = base.value("seconds", 0.0) + demo::seconds_since(start);
    save("base");
  }
  if (wants(a, "eval")) {
    if (checkpoint.empty()) checkpoint = dir / "runs" / "base";
    summary["eval"] = eval_stage(a, r, checkpoint, dir / "eval");
    save("eval");
  }
  if (wants(a, "teacher") && wants(a, "base")) {
    const fs::path assets = a.assets.empty() ? dir / "assets" : fs::path(a.assets);
    fs::create_directories(assets);
    fs::copy_file(dir / "teacher" / "radio_tiny_sim.safetensors", assets / "radio_tiny_sim.safetensors",
                  fs::copy_options::overwrite_existing);
    copy_tree(checkpoint / "pretrained_model", assets / "pi05_mini_sim_base");
    write_file_atomically(assets / "pretrain.json", summary.dump(2) + "\n");
    std::cout << "demo pretrain: assets in " << assets.string() << "\n";
  }
}
#else
void run_pretrain(const PretrainArgs&) {
  fail("'fibertune demo pretrain' is not available: the pick-place benchmark was not built (MuJoCo or the GL ",
       "headers were not found at configure time; Debian: libmujoco-dev libosmesa6-dev libegl-dev)");
}
#endif

}  // namespace

void register_demo_pretrain(CLI::App& demo, Action& action) {
  static PretrainArgs args;
  auto* p = demo.add_subcommand("pretrain", "Regenerate the pretrained teacher and base policy the demo fine-tunes");
  p->add_option("--out", args.out, "Working folder (reused and resumed when it exists)")->capture_default_str();
  p->add_option("--assets", args.assets, "Where to write the shippable assets (default: OUT/assets)");
  p->add_option("--stages", args.stages, "Stages to run: teacher, source, base, eval")
      ->delimiter(',')
      ->capture_default_str();
  p->add_option("--renderer", args.renderer, "osmesa or egl")->capture_default_str();
  p->add_flag("--quick", args.quick, "A smoke run of every stage at the smallest size");
  p->callback([&action] { action = [] { run_pretrain(args); }; });
}

}  // namespace fibertune::cli
