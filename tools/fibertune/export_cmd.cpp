// `fibertune export`: a training checkpoint (or a LeRobot policy folder with its dataset's
// statistics, train/policy_source.h) as a deployable policy folder.
//
//   fibertune export --checkpoint runs/ft --format lerobot --out deploy/ft [--dtype bfloat16]
//
// A checkpoint's pretrained_model/ is already in LeRobot's layout (train/checkpoint.h), so what
// export adds is: validation by a full load of the policy through make_policy (a truncated or
// mismatched checkpoint fails here, not on the robot), dtype conversion (--dtype), and dropping
// the training state (optimiser moments, objective state, loader position). The output holds
// what Policy::save_pretrained writes (pi0.5: model.safetensors + config.json with LeRobot's
// names) and fibertune_processor.json (cameras, widths, normalisation statistics). It is
// written into a temporary sibling folder and renamed into place, so `--out` never holds a
// partial export.
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <optional>
#include <string>
#include <system_error>

#include <fmt/format.h>

#include "commands.h"
#include "core/atomic_file.h"
#include "core/error.h"
#include "io/safetensors.h"
#include "models/policy.h"
#include "train/checkpoint.h"
#include "train/policy_source.h"

namespace fibertune::cli {
namespace {

namespace fs = std::filesystem;

struct ExportArgs {
  std::string checkpoint;
  std::string format = "lerobot";
  std::string out;
  std::string dtype = "keep";
  std::string tokenizer;
  std::string stats;
  bool force = false;
};

constexpr const char* kFormats = "lerobot";

// --dtype -> the conversion save_pretrained applies (nothing: keep each tensor's dtype).
std::optional<torch::ScalarType> export_dtype(const std::string& name) {
  if (name == "keep") return std::nullopt;
  if (name == "float32") return torch::kFloat;
  if (name == "bfloat16") return torch::kBFloat16;
  fail("unknown --dtype '", name, "' (available: keep, float32, bfloat16)");
}

bool inside(const fs::path& path, const fs::path& dir) {
  const auto p = fs::weakly_canonical(path), d = fs::weakly_canonical(dir);
  auto pi = p.begin();
  for (auto di = d.begin(); di != d.end(); ++di, ++pi) {
    if (di->empty()) continue;  // a trailing separator
    if (pi == p.end() || *pi != *di) return false;
  }
  return true;
}

std::string human_bytes(uintmax_t bytes) {
  const auto b = static_cast<double>(bytes);
  if (bytes >= (uintmax_t{1} << 30)) return fmt::format("{:.2f} GiB", b / (1 << 30));
  if (bytes >= (uintmax_t{1} << 20)) return fmt::format("{:.1f} MiB", b / (1 << 20));
  return fmt::format("{:.1f} KiB", b / 1024);
}

// Publishes the finished folder `tmp` as `out`: a plain rename when `out` is absent or an empty
// folder; otherwise (--force) an atomic exchange where the filesystem has one, the old content
// then removed from `tmp`'s name.
void run_export(const ExportArgs& a) {
  check(a.format == "lerobot", "unknown --format '", a.format, "' (available: ", kFormats, ")");
  const auto dtype = export_dtype(a.dtype);
  check(!a.out.empty(), "--out is required");
  const fs::path out = fs::path(a.out).lexically_normal();
  const auto out_status = fs::symlink_status(out);
  if (fs::exists(out_status)) {
    check(fs::is_directory(out_status), out.string(), ": exists and is not a directory");
    check(a.force || fs::is_empty(out), out.string(), ": exists and is not empty (--force replaces it)");
  }

  const auto read = read_policy(a.checkpoint, {a.stats, a.tokenizer});
  check(!inside(out, read.dir) && !inside(read.dir, out), out.string(), ": overlaps the checkpoint ", read.dir.string(),
        " (export to a folder of its own)");
  PolicyOptions options = read.processor.policy;
  options.pretrained = read.pretrained_model;
  if (!a.tokenizer.empty()) options.tokenizer = a.tokenizer;
  // keep: the run's own precision reproduces the checkpoint's per-tensor dtypes (bf16 with
  // LeRobot's float32 modules); a conversion starts from full precision (bf16 -> f32 is exact).
  if (dtype) options.dtype = "float32";
  options.freeze_vision_encoder = options.train_expert_only = options.gradient_checkpointing = false;
  const auto policy = make_policy(options);  // the full load: every tensor, name and shape checked
  fs::create_directories(out.parent_path().empty() ? fs::path(".") : out.parent_path());
  const fs::path tmp = out.parent_path() / ("." + out.filename().string() + ".export." + std::to_string(::getpid()));
  fs::remove_all(tmp);
  try {
    policy->save_pretrained(tmp, dtype);
    PolicyProcessor processor = read.processor;
    processor.policy.tokenizer = options.tokenizer;  // --tokenizer, when given, travels with the export
    write_policy_processor(tmp, processor);
    // Atomic with the kernel's emptiness check: files that appeared in `out` since ours survive.
    publish_directory(tmp, out, a.force);
  } catch (...) {
    std::error_code ignored;
    fs::remove_all(tmp, ignored);
    throw;
  }

  std::string weights = "weights";
  if (fs::exists(out / "model.safetensors")) {
    const auto file = safetensors::File::open(out / "model.safetensors");
    weights = "model.safetensors (" + std::to_string(file.tensors().size()) + " tensors, " +
              human_bytes(fs::file_size(out / "model.safetensors")) + ")";
  }
  std::cout << "exported " << policy->config_name() << " step " << read.progress.step << " from " << read.dir.string()
            << " to " << out.string() << ": " << weights << ", config.json, fibertune_processor.json (lerobot, dtype "
            << a.dtype << ")\n";
}

}  // namespace

void register_export(CLI::App& app, Action& action) {
  auto args = std::make_shared<ExportArgs>();
  auto* sub =
      app.add_subcommand("export", "Export a trained checkpoint as a deployable policy folder (LeRobot format)");
  sub->footer(
      "A checkpoint's pretrained_model/ is already LeRobot's layout; export validates it by a full load,\n"
      "converts the dtype (--dtype) and drops the training state (optimiser, objective, loader position).\n"
      "The output holds model.safetensors and config.json (LeRobot's names) and fibertune_processor.json\n"
      "(cameras, widths, normalisation statistics); it is written aside and renamed into place.");
  sub->add_option("--checkpoint", args->checkpoint,
                  "A run directory, its checkpoints/, a step directory or its pretrained_model/, a policy folder, "
                  "or a LeRobot policy folder (with --stats)")
      ->required();
  sub->add_option("--stats", args->stats,
                  "A LeRobot policy folder's dataset statistics (DATASET/meta/stats.json), written into the export");
  sub->add_option("--format", args->format, std::string("Output format: ") + kFormats)->capture_default_str();
  sub->add_option("--out", args->out, "Output folder (must not exist or be empty, unless --force)")->required();
  sub->add_option("--dtype", args->dtype, "Tensor dtype: keep (each tensor's own), float32 or bfloat16")
      ->capture_default_str();
  sub->add_option("--tokenizer", args->tokenizer,
                  "SentencePiece model, when the run's is no longer at the path it recorded (PaliGemma's for a "
                  "LeRobot pi05 folder)");
  sub->add_flag("--force", args->force, "Replace a non-empty --out");
  sub->callback([args, &action] { action = [args] { run_export(*args); }; });
}

}  // namespace fibertune::cli
