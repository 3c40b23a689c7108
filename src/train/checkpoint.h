// Training checkpoints, in LeRobot's layout so that a checkpoint's policy is directly loadable
// by the user's stack (ref: lerobot utils/train_utils.py save_checkpoint):
//
//   RUN/checkpoints/
//     000500/
//       pretrained_model/          the policy as Policy::save_pretrained writes it (pi0.5:
//         config.json              LeRobot's config.json + model.safetensors, original names)
//         model.safetensors
//         fibertune_processor.json  what inference needs besides weights (PolicyProcessor)
//       training_state/
//         training_step.json       step, loader position, seeds, metrics of the last step
//         optimizer_state.safetensors   AdamW::state()
//         objective_state.safetensors   Objective::state() (probe, adapter); absent for baseline
//     last -> 000500               symlink to the newest complete checkpoint
//
// A checkpoint is written into `<step>.partial/` (every directory fsynced) and renamed into
// place when complete, then `last` (a relative symlink, so the run directory can move) is
// repointed by renaming a fresh symlink over it; an interrupted write leaves the previous
// checkpoint and `last` intact. Older checkpoints beyond keep_last, and `.partial` leftovers of
// interrupted writes, are removed only after the new one is in place. Rewriting an existing
// step replaces it with an atomic exchange where the filesystem has one.
//
// `fibertune export` (tools/fibertune/export_cmd.cpp) turns a checkpoint into a deployable
// folder: pretrained_model/ is already LeRobot's layout, so export validates it by a full load,
// converts the dtype and leaves the training state behind.
#pragma once

#include <torch/torch.h>

#include <nlohmann/json.hpp>

#include <cstdint>
#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "data/loader.h"
#include "data/normalize.h"
#include "models/policy.h"
#include "train/processor_settings.h"
#include "train/training_progress.h"

namespace fibertune {

// What turns robot observations into policy inputs and policy outputs into robot actions,
// besides the weights: the dataset's camera keys, widths and normalisation (the settings of
// train/processor_settings.h) and the statistics the run normalised with. Saved next to the
// weights so that eval and serve reproduce the training preprocessing exactly.
struct PolicyProcessor : ProcessorSettings {
  FeatureStats state_stats;
  FeatureStats action_stats;  // of the offsets in delta_action_dims (data/delta_actions.h)
};

// The processor a run saves from its loader's options: cameras, image size, keys,
// normalisation, delta dimensions and the statistics of the state and action keys, with the
// dataset's widths, control rate and robot type. loader_options_for() is the way back; the two
// live side by side so that a field added to one direction is seen in the other.
PolicyProcessor processor_for(const PolicyOptions& policy, const LoaderOptions& loader, int64_t state_dim,
                              int64_t action_dim, double fps, std::string robot_type);
// Loader options that preprocess as the run that saved `processor` did (its cameras, size,
// keys, normalisation, statistics), padded to the policy's widths and chunked to its horizon.
// Batching, order and episodes are left at their defaults for the caller to choose.
LoaderOptions loader_options_for(const PolicyProcessor& processor, int64_t action_horizon, int64_t max_state_dim,
                                 int64_t max_action_dim);

// fibertune_processor.json: the settings (train/processor_settings.h) with "state_stats" and
// "action_stats" as nested lists of float64 (float32 statistics widen exactly) like
// meta/stats.json, undefined ones left out; JSON has no NaN or infinity, so a non-finite
// statistic throws fibertune::Error naming it.
nlohmann::json to_json(const PolicyProcessor& processor);
// Throws fibertune::Error naming `origin` and the field that is missing or malformed (e.g.
// "FILE.policy: missing field 'dtype'"). Statistics come back as float64 tensors.
PolicyProcessor policy_processor_from_json(const nlohmann::json& json, const std::string& origin);

// Writes FOLDER/fibertune_processor.json. A tokenizer named by the processor is copied to
// FOLDER/tokenizer.model and named relatively, so that the folder carries everything inference
// needs and never points elsewhere on the machine that wrote it.
void write_policy_processor(const std::filesystem::path& folder, const PolicyProcessor& processor);

struct CheckpointWrite {
  PolicyModel* policy = nullptr;                                    // required
  const PolicyProcessor* processor = nullptr;                       // required
  const std::map<std::string, torch::Tensor>* optimizer = nullptr;  // AdamW::state(); null: no file
  const std::map<std::string, torch::Tensor>* objective = nullptr;  // Objective::state(); may be null
  TrainingProgress progress;
};

// Writes RUN/checkpoints/<step, 6 digits>/ as above (the policy through save_pretrained with
// each tensor in its own dtype, so a mixed-precision model resumes bit for bit), repoints
// `last`, then removes all but the keep_last highest-numbered checkpoints, never the one just
// written (keep_last <= 0 keeps all). Returns the checkpoint directory. Throws fibertune::Error
// naming the path on any failure, after removing its own `.partial` directory (nothing
// complete is removed, `last` is unchanged).
std::filesystem::path write_checkpoint(const std::filesystem::path& run_dir, const CheckpointWrite& what,
                                       int keep_last);

// The checkpoint directory `path` names: a run directory (its checkpoints/last), a
// checkpoints/ directory (its last), a step directory, or a step's pretrained_model/; returned
// canonical (symlinks resolved). A step directory is complete when it holds
// pretrained_model/config.json, pretrained_model/fibertune_processor.json and
// training_state/training_step.json (written last). Throws fibertune::Error naming the path
// when none of these holds a complete checkpoint, naming the missing file or the dangling
// `last` where there is one.
std::filesystem::path resolve_checkpoint(const std::filesystem::path& path);

struct CheckpointRead {
  std::filesystem::path dir;               // the step directory
  std::filesystem::path pretrained_model;  // dir / "pretrained_model"
  PolicyProcessor processor;
  TrainingProgress progress;
  std::map<std::string, torch::Tensor> optimizer;  // empty when not requested or absent
  std::map<std::string, torch::Tensor> objective;  // empty when absent or not requested
};

// Reads a checkpoint's metadata and, with `training_state`, the optimiser and objective
// tensors (CPU). The policy weights are loaded by the caller through make_policy with
// PolicyOptions::pretrained = pretrained_model. Without `training_state`, `path` may also be a
// policy folder (what `fibertune export` writes and assets/ ships: config.json,
// model.safetensors and fibertune_processor.json side by side); dir and pretrained_model are
// then that folder and progress stays default. The processor's tokenizer comes back as a path
// inside the folder (a relative name resolved there; an absolute one or one leading out of the
// folder is refused). Throws fibertune::Error naming the file.
CheckpointRead read_checkpoint(const std::filesystem::path& path, bool training_state = true);

// Whether `path` is such a policy folder (config.json and fibertune_processor.json in it).
bool is_policy_folder(const std::filesystem::path& path);

}  // namespace fibertune
