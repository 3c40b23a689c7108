#include "train/checkpoint.h"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <system_error>

#include <fmt/format.h>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/json_file.h"
#include "core/safe_path.h"
#include "data/stats.h"
#include "nn/tensor_file.h"

namespace fibertune {
namespace {

namespace fs = std::filesystem;
using Json = nlohmann::json;

// ---- statistics as JSON lists (the meta/stats.json convention of data/stats.h) ------------

// A float64 copy of `t` as nested lists. JSON has no NaN or infinity (they would be written
// as null and come back as an error), so those are refused here, naming the statistic.
Json json_from_tensor(const torch::Tensor& t, const std::string& where) {
  const auto x = t.detach().to(torch::kCPU, torch::kDouble);
  check(torch::isfinite(x).all().item<bool>(), where, ": statistics must be finite to be saved as JSON");
  return stat_tensor_to_json(x);
}

Json stats_to_json(const FeatureStats& stats, const std::string& where) {
  Json out = Json::object();
  for (const auto& name : stat_names()) {
    const auto& t = stat_by_name(stats, name);
    if (t.defined()) out[name] = json_from_tensor(t, where + "." + name);
  }
  return out;
}

FeatureStats feature_stats(const StatsArrays& arrays) {
  FeatureStats stats;
  for (const auto& [name, array] : arrays) stat_by_name(stats, name) = stat_tensor(array);
  return stats;
}

// ---- files -------------------------------------------------------------------------------

// fsync of a directory, so that the entries created or renamed in it are on disk before the
// rename that publishes them.
void sync_directory(const fs::path& dir) {
  const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY);
  if (fd < 0) fail(dir.string(), ": cannot open the directory for fsync: ", std::strerror(errno));
  const int error = ::fsync(fd) == 0 ? 0 : errno;
  ::close(fd);
  if (error != 0) fail(dir.string(), ": fsync failed: ", std::strerror(error));
}

void sync_tree(const fs::path& dir) {
  for (const auto& entry : fs::recursive_directory_iterator(dir))
    if (entry.is_directory() && !entry.is_symlink()) sync_directory(entry.path());
  sync_directory(dir);
}

// LeRobot's step directory name: zero-padded to 6 digits (ref: lerobot utils/train_utils.py
// get_step_identifier), wider only when the step needs it.
std::string step_name(int64_t step) { return fmt::format("{:06}", step); }

// A step directory's name (all digits) -> its step; nothing for anything else.
std::optional<int64_t> parse_step_name(const std::string& name) {
  if (name.empty() || name.size() > 18) return std::nullopt;
  if (!std::all_of(name.begin(), name.end(), [](char c) { return c >= '0' && c <= '9'; })) return std::nullopt;
  return std::stoll(name);
}

constexpr const char* kPretrained = "pretrained_model";
constexpr const char* kTrainingState = "training_state";
constexpr const char* kProcessorFile = "fibertune_processor.json";
constexpr const char* kTokenizerFile = "tokenizer.model";
constexpr const char* kProgressFile = "training_step.json";
constexpr const char* kOptimizerFile = "optimizer_state.safetensors";
constexpr const char* kObjectiveFile = "objective_state.safetensors";

// The first file a complete step directory lacks; empty when it has them all.
std::string missing_part(const fs::path& dir) {
  for (const fs::path& part : {fs::path(kPretrained) / "config.json", fs::path(kPretrained) / kProcessorFile,
                               fs::path(kTrainingState) / kProgressFile})
    if (!fs::is_regular_file(dir / part)) return part.string();
  return {};
}

// The step directory a `last` symlink names, or an error naming the link.
fs::path follow_last(const fs::path& last) {
  std::error_code ec;
  const auto target = fs::read_symlink(last, ec);
  // The writer links `last` to a sibling step folder by name; a link elsewhere is not its.
  if (!ec) check_path_component(target.string(), last.string() + ": link target");
  const fs::path step = ec ? last : last.parent_path() / target;  // a plain directory is accepted too
  check(lies_under(last.parent_path(), step), last.string(), ": points outside ", last.parent_path().string());
  check(fs::is_directory(step), last.string(), ": points to ", step.string(), ", which does not exist");
  const auto missing = missing_part(step);
  check(missing.empty(), last.string(), ": points to ", step.string(), ", which lacks ", missing);
  return fs::canonical(step);
}

// Every step directory under `checkpoints`, by step.
std::vector<std::pair<int64_t, fs::path>> step_directories(const fs::path& checkpoints) {
  std::vector<std::pair<int64_t, fs::path>> steps;
  for (const auto& entry : fs::directory_iterator(checkpoints)) {
    if (entry.is_symlink() || !entry.is_directory()) continue;
    if (const auto step = parse_step_name(entry.path().filename().string())) steps.emplace_back(*step, entry.path());
  }
  std::sort(steps.begin(), steps.end());
  return steps;
}

}  // namespace

// ---- PolicyProcessor -----------------------------------------------------------------------

nlohmann::json to_json(const PolicyProcessor& p) {
  Json json = to_json(static_cast<const ProcessorSettings&>(p));
  json["state_stats"] = stats_to_json(p.state_stats, "state_stats");
  json["action_stats"] = stats_to_json(p.action_stats, "action_stats");
  return json;
}

PolicyProcessor processor_for(const PolicyOptions& policy, const LoaderOptions& loader, int64_t state_dim,
                              int64_t action_dim, double fps, std::string robot_type) {
  PolicyProcessor p;
  p.policy = policy;
  p.policy.pretrained.clear();  // the weights travel beside the processor, not by name
  p.cameras = loader.cameras;
  p.image_size = loader.image_size;
  p.state_key = loader.state_key;
  p.action_key = loader.action_key;
  p.state_dim = state_dim;
  p.action_dim = action_dim;
  p.state_norm = loader.state_norm;
  p.action_norm = loader.action_norm;
  p.delta_action_dims = loader.delta_action_dims;
  if (auto it = loader.stats.find(p.state_key); it != loader.stats.end()) p.state_stats = it->second;
  if (auto it = loader.stats.find(p.action_key); it != loader.stats.end()) p.action_stats = it->second;
  p.fps = fps;
  p.robot_type = std::move(robot_type);
  return p;
}

LoaderOptions loader_options_for(const PolicyProcessor& p, int64_t action_horizon, int64_t max_state_dim,
                                 int64_t max_action_dim) {
  LoaderOptions l;
  l.cameras = p.cameras;
  l.image_size = p.image_size;
  l.action_horizon = action_horizon;
  l.state_key = p.state_key;
  l.action_key = p.action_key;
  l.max_state_dim = max_state_dim;
  l.max_action_dim = max_action_dim;
  l.state_norm = p.state_norm;
  l.action_norm = p.action_norm;
  l.delta_action_dims = p.delta_action_dims;
  l.stats[p.state_key] = p.state_stats;
  l.stats[p.action_key] = p.action_stats;
  return l;
}

PolicyProcessor policy_processor_from_json(const nlohmann::json& json, const std::string& origin) {
  ProcessorFile file = processor_file_from_json(json, origin);
  PolicyProcessor p;
  static_cast<ProcessorSettings&>(p) = std::move(file.settings);
  p.state_stats = feature_stats(file.state_stats);
  p.action_stats = feature_stats(file.action_stats);
  return p;
}

// ---- write ---------------------------------------------------------------------------------

fs::path write_checkpoint(const fs::path& run_dir, const CheckpointWrite& what, int keep_last) {
  check(what.policy != nullptr, "write_checkpoint: no policy given");
  check(what.processor != nullptr, "write_checkpoint: no policy processor given");
  check(what.progress.step >= 0, "write_checkpoint: negative step ", what.progress.step);
  const fs::path checkpoints = run_dir / "checkpoints";
  const std::string name = step_name(what.progress.step);
  const fs::path final_dir = checkpoints / name;
  const fs::path partial = checkpoints / (name + ".partial");
  // Checked before anything is written: rename(2) cannot put a symlink over a directory.
  check(!fs::is_directory(fs::symlink_status(checkpoints / "last")), (checkpoints / "last").string(),
        ": is a directory, not the symlink to the newest checkpoint");
  try {
    fs::create_directories(checkpoints);
    fs::remove_all(partial);  // an earlier interrupted write of this step
    fs::create_directories(partial / kTrainingState);

    // Each tensor in its own dtype: a mixed-precision model resumes bit for bit.
    what.policy->save_pretrained(partial / kPretrained, std::nullopt);
    write_policy_processor(partial / kPretrained, *what.processor);
    const auto save_map = [&](const fs::path& path, const std::map<std::string, torch::Tensor>& state) {
      std::vector<std::pair<std::string, torch::Tensor>> tensors(state.begin(), state.end());
      save_tensors(path, tensors, {{"format", "pt"}});
    };
    if (what.optimizer != nullptr) save_map(partial / kTrainingState / kOptimizerFile, *what.optimizer);
    if (what.objective != nullptr) save_map(partial / kTrainingState / kObjectiveFile, *what.objective);
    // training_step.json last: its presence marks the directory complete (missing_part).
    write_file_atomically(partial / kTrainingState / kProgressFile, to_json(what.progress).dump(2) + "\n");
    sync_tree(partial);

    publish_directory(partial, final_dir, /*replace=*/true);  // a rewritten step replaces the old one
    sync_directory(checkpoints);

    // `last`: a fresh symlink renamed over the old one (rename(2) replaces it atomically).
    const fs::path last = checkpoints / "last";
    const fs::path last_tmp = checkpoints / (".last.tmp." + std::to_string(::getpid()));
    fs::remove(last_tmp);
    fs::create_directory_symlink(name, last_tmp);
    fs::rename(last_tmp, last);
    sync_directory(checkpoints);
  } catch (const fs::filesystem_error& e) {
    std::error_code ignored;
    fs::remove_all(partial, ignored);  // frees the space; `last` and older checkpoints are untouched
    fail(final_dir.string(), ": cannot write the checkpoint: ", e.what());
  } catch (...) {
    std::error_code ignored;
    fs::remove_all(partial, ignored);
    throw;
  }

  // Pruning only once the new checkpoint and `last` are in place. Leftover `.partial`
  // directories of other steps are incomplete by construction (one writer per run) and go too.
  try {
    for (const auto& entry : fs::directory_iterator(checkpoints)) {
      const auto file = entry.path().filename().string();
      if (file.size() > 8 && file.compare(file.size() - 8, 8, ".partial") == 0 && !entry.is_symlink())
        fs::remove_all(entry.path());
    }
    if (keep_last > 0) {
      auto steps = step_directories(checkpoints);
      const size_t keep = static_cast<size_t>(keep_last);
      for (size_t i = 0; i + keep < steps.size(); ++i)
        if (steps[i].second != final_dir) fs::remove_all(steps[i].second);
    }
  } catch (const fs::filesystem_error& e) {
    fail(checkpoints.string(), ": cannot remove old checkpoints: ", e.what());
  }
  return final_dir;
}

// ---- resolve and read ----------------------------------------------------------------------

fs::path resolve_checkpoint(const fs::path& path) {
  const auto status = fs::status(path);
  check(fs::exists(status), path.string(), ": no such checkpoint (the path does not exist)");
  check(fs::is_directory(status), path.string(), ": expected a checkpoint directory, found a file");
  if (path.filename() == kPretrained || (path.filename().empty() && path.parent_path().filename() == kPretrained)) {
    const auto step = fs::canonical(path).parent_path();
    const auto missing = missing_part(step);
    check(missing.empty(), path.string(), ": a pretrained_model/ directory outside a complete checkpoint (",
          step.string(), " lacks ", missing, ")");
    return step;
  }
  if (fs::exists(fs::symlink_status(path / "last"))) return follow_last(path / "last");
  if (fs::exists(fs::symlink_status(path / "checkpoints" / "last"))) return follow_last(path / "checkpoints" / "last");
  if (fs::is_directory(path / kPretrained) || fs::is_directory(path / kTrainingState)) {
    const auto missing = missing_part(path);
    check(missing.empty(), path.string(), ": incomplete checkpoint, it lacks ", missing);
    return fs::canonical(path);
  }
  if (fs::is_directory(path / "checkpoints"))
    fail(path.string(), ": the run has no complete checkpoint yet (checkpoints/last is missing)");
  fail(path.string(),
       ": not a checkpoint (expected a run directory with checkpoints/last, a checkpoints/ "
       "directory with last, a step directory with pretrained_model/ and training_state/, or a "
       "step's pretrained_model/)");
}

void write_policy_processor(const fs::path& folder, const PolicyProcessor& processor) {
  PolicyProcessor stored = processor;
  if (!processor.policy.tokenizer.empty()) {
    const fs::path copy = folder / kTokenizerFile;
    std::error_code not_there;  // equivalent() needs both to exist
    if (!fs::equivalent(processor.policy.tokenizer, copy, not_there))
      fs::copy_file(processor.policy.tokenizer, copy, fs::copy_options::overwrite_existing);
    stored.policy.tokenizer = kTokenizerFile;
  }
  write_file_atomically(folder / kProcessorFile, to_json(stored).dump(2) + "\n");
}

bool is_policy_folder(const fs::path& path) {
  return fs::is_regular_file(path / "config.json") && fs::is_regular_file(path / kProcessorFile);
}

// FOLDER/fibertune_processor.json, its tokenizer resolved inside FOLDER.
PolicyProcessor read_policy_processor(const fs::path& folder) {
  const auto path = folder / kProcessorFile;
  PolicyProcessor p = policy_processor_from_json(read_json_file(path), path.string());
  auto& tokenizer = p.policy.tokenizer;
  if (!tokenizer.empty()) tokenizer = resolve_under(folder, tokenizer.string(), path.string() + ".policy.tokenizer");
  return p;
}

CheckpointRead read_checkpoint(const fs::path& path, bool training_state) {
  CheckpointRead read;
  if (!training_state && is_policy_folder(path) && path.filename() != kPretrained) {
    read.dir = read.pretrained_model = fs::canonical(path);
    read.processor = read_policy_processor(read.dir);
    return read;
  }
  read.dir = resolve_checkpoint(path);
  read.pretrained_model = read.dir / kPretrained;
  read.processor = read_policy_processor(read.pretrained_model);
  const auto progress_path = read.dir / kTrainingState / kProgressFile;
  read.progress = training_progress_from_json(read_json_file(progress_path), progress_path.string());
  if (training_state) {
    const auto optimizer = read.dir / kTrainingState / kOptimizerFile;
    if (fs::exists(optimizer)) read.optimizer = load_tensors(optimizer);
    const auto objective = read.dir / kTrainingState / kObjectiveFile;
    if (fs::exists(objective)) read.objective = load_tensors(objective);
  }
  return read;
}

}  // namespace fibertune
