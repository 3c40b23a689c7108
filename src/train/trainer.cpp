// The training loop (train/trainer.h).
#include "train/trainer.h"

#include <ATen/CPUGeneratorImpl.h>
#include <fmt/format.h>
#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <ctime>
#include <fstream>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/json_file.h"
#include "core/log.h"
#include "core/rng.h"
#include "data/batch_hash.h"
#include "data/delta_actions.h"
#include "data/lerobot/dataset.h"
#include "data/split.h"
#include "nn/device.h"
#include "nn/runtime.h"
#include "train/checkpoint.h"
#include "train/policy_source.h"
#include "train/train_config.h"
#include "train/validation.h"

#ifndef FIBERTUNE_GIT_REVISION
#define FIBERTUNE_GIT_REVISION "unknown"
#endif

namespace fibertune {
namespace fs = std::filesystem;

nlohmann::json StepMetrics::to_json() const {
  // NaN (a quantity the variant does not compute) is written as null.
  const auto num = [](double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(nullptr); };
  return {{"step", step},
          {"lr", lr},
          {"task_loss", num(task_loss)},
          {"aux_weighted", num(aux_weighted)},
          {"align", num(align)},
          {"rank", num(rank)},
          {"lambda_align", lambda_align},
          {"lambda_rank", lambda_rank},
          {"rho_aux", num(rho_aux)},
          {"h_shape", num(h_shape)},
          {"removed_energy", num(removed_energy)},
          {"probe_mse", num(probe_mse)},
          {"align_cosine", num(align_cosine)},
          {"grad_norm", num(grad_norm)},
          {"samples_per_s", samples_per_s},
          {"val_task_loss", num(val_task_loss)},
          {"diag_probe_r2", num(diag_probe_r2)},
          {"diag_residual_cka", num(diag_residual_cka)},
          {"diag_residual_effective_rank", num(diag_residual_effective_rank)},
          {"diag_h_shape", num(diag_h_shape)},
          {"batch_hash", batch_hash},
          {"batch_chain", batch_chain}};
}

namespace {

// The per-step sums the trainer keeps on the device, in this order (metrics.jsonl's means).
enum StepSum : int64_t { kTask, kAux, kAlign, kRank, kRho, kHShape, kRemoved, kProbeMse, kStepSums };

void validate(const TrainOptions& o) {
  check(!o.output_dir.empty(), "train.output_dir: the run directory is required");
  check(!o.data.dataset.empty(), "data.dataset: the dataset directory is required");
  check(o.steps >= 1, "train.steps must be >= 1, got ", o.steps);
  check(o.grad_accum >= 1, "train.grad_accum must be >= 1, got ", o.grad_accum);
  check(o.log_every >= 1, "train.log_every must be >= 1, got ", o.log_every);
  check(o.save_every >= 1, "train.save_every must be >= 1, got ", o.save_every);
  check(o.keep_last >= 0, "train.keep_last must be >= 0, got ", o.keep_last);
  check(o.data.val_fraction >= 0 && o.data.val_fraction < 1, "data.val_fraction must be in [0, 1), got ",
        o.data.val_fraction);
  check(o.val_every >= 0, "train.val_every must be >= 0, got ", o.val_every);
  check(o.val_every == 0 || o.data.val_fraction > 0,
        "train.val_every needs held-out episodes: set data.val_fraction > 0");
  check(o.diagnose_every >= 0, "train.diagnose_every must be >= 0, got ", o.diagnose_every);
  check(o.diagnose_every == 0 || o.data.val_fraction > 0,
        "train.diagnose_every needs held-out episodes: set data.val_fraction > 0");
}

std::string utc_now() {
  const auto t = std::chrono::system_clock::to_time_t(std::chrono::system_clock::now());
  std::tm tm{};
  gmtime_r(&t, &tm);
  char text[32];
  std::strftime(text, sizeof text, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return text;
}

// The camera slots: data.camera_keys in order, or every dataset camera. A slot is named by its
// dataset key (LeRobot's pi0.5 names its image features so); "" becomes an empty slot.
std::vector<CameraSlot> camera_slots(const TrainDataOptions& data, const FrameSource& source, int64_t max_cameras) {
  std::vector<CameraSlot> slots;
  const auto keys = data.camera_keys.empty() ? source.camera_keys() : data.camera_keys;
  const auto available = source.camera_keys();
  for (size_t i = 0; i < keys.size(); ++i) {
    if (keys[i].empty()) {
      slots.push_back({"empty_camera_" + std::to_string(i), ""});
      continue;
    }
    check(std::find(available.begin(), available.end(), keys[i]) != available.end(), "data.camera_keys: the dataset ",
          data.dataset.string(), " has no camera '", keys[i], "'");
    slots.push_back({keys[i], keys[i]});
  }
  check(!slots.empty(), "data.camera_keys: the dataset ", data.dataset.string(),
        " has no camera, and the policy needs one");
  check(static_cast<int64_t>(slots.size()) <= max_cameras, "data.camera_keys: ", slots.size(),
        " cameras, but the policy has ", max_cameras, " camera slots");
  return slots;
}

// Rewrites metrics.jsonl keeping the lines of steps before `step` (a resumed run repeats the
// later ones).
void truncate_metrics(const fs::path& path, int64_t step) {
  if (!fs::exists(path)) return;
  std::ifstream in(path);
  std::string line, kept;
  while (std::getline(in, line)) {
    if (line.empty()) continue;
    nlohmann::json j;
    try {
      j = nlohmann::json::parse(line);
    } catch (const nlohmann::json::exception&) {
      break;  // a line cut by the interruption ends the usable log
    }
    if (!j.contains("step") || !j["step"].is_number_integer() || j["step"].get<int64_t>() >= step) break;
    kept += line + "\n";
  }
  write_file_atomically(path, kept);
}

nlohmann::json read_json_or_null(const fs::path& path) {
  if (!fs::exists(path)) return nullptr;
  try {
    return read_json_file(path);
  } catch (const Error&) {
    return nullptr;
  }
}

// The checkpoint a run resumes from: none for a fresh run directory. Refuses a directory that
// holds one when resuming is off, and one trained under another seed.
std::optional<CheckpointRead> resume_point(const TrainOptions& options) {
  const fs::path run_dir = options.output_dir;
  // symlink_status: a dangling `last` is a damaged run, refused by resolve_checkpoint, not an empty
  // folder to start afresh in (which would rewrite the run's config.toml and metrics.jsonl).
  if (!fs::exists(fs::symlink_status(run_dir / "checkpoints" / "last"))) return std::nullopt;
  const fs::path step_dir = resolve_checkpoint(run_dir);
  check(options.resume, "train.resume=false, but ", run_dir.string(), " already holds the checkpoint ",
        step_dir.string(), " (remove it, pick another train.output_dir, or resume)");
  auto resumed = read_checkpoint(step_dir, /*training_state=*/true);
  check(resumed.progress.seed == options.seed, "train.seed ", options.seed, " differs from the seed ",
        resumed.progress.seed, " of the checkpoint ", resumed.dir.string());
  return resumed;
}

EpisodeSplit split_for(const TrainOptions& options, const LeRobotDataset& dataset) {
  if (options.data.val_fraction <= 0) return {};
  SplitOptions split_options;
  split_options.validation_fraction = options.data.val_fraction;
  split_options.seed = options.data.loader.seed;
  return split_episodes(dataset.episodes(), split_options);
}

// data.loader completed with this rank's share, the training episodes, the policy's shapes
// and the dataset's statistics (the action's recomputed for delta actions).
LoaderOptions loader_options_for(const TrainOptions& options, const LeRobotDataset& dataset, const EpisodeSplit& split,
                                 const PolicyModel& policy, const ProcessGroup& group) {
  LoaderOptions l = options.data.loader;
  l.world_size = group.world_size();
  l.rank = group.rank();
  l.episodes = split.train;
  l.cameras = camera_slots(options.data, dataset, policy.max_cameras());
  l.image_size = policy.image_size();
  l.action_horizon = policy.horizon();
  l.max_state_dim = policy.max_state_dim();
  l.max_action_dim = policy.max_action_dim();
  l.stats = dataset.stats();
  if (!l.delta_action_dims.empty())
    l.stats[l.action_key] =
        delta_action_stats(dataset, split.train, l.state_key, l.action_key, l.action_horizon, l.delta_action_dims);
  if (options.data.augment.enabled) l.image_transform = openpi_augment_transform(options.data.augment);
  return l;
}

// config.toml (the resolved options), run.json (this invocation appended to the earlier ones)
// and metrics.jsonl (emptied, or cut back to the resumed step). Rank 0 only.
void write_run_files(const TrainOptions& options, const EpisodeSplit& split, int64_t world_size, int64_t start_step,
                     bool resumed, const std::string& started) {
  const fs::path run_dir = options.output_dir;
  fs::create_directories(run_dir);
  TrainOptions copy = options;
  Config resolved;
  bind_train_options(resolved, copy);
  write_file_atomically(run_dir / "config.toml", resolved.to_toml());

  nlohmann::json run = read_json_or_null(run_dir / "run.json");
  if (!resumed || !run.is_object()) run = nlohmann::json::object();
  run["seed"] = options.seed;
  run["data_seed"] = options.data.loader.seed;
  run["git_revision"] = FIBERTUNE_GIT_REVISION;
  run["libtorch"] = std::to_string(TORCH_VERSION_MAJOR) + "." + std::to_string(TORCH_VERSION_MINOR) + "." +
                    std::to_string(TORCH_VERSION_PATCH);
  run["runtime"] = runtime_summary();
  run["world_size"] = world_size;
  run["variant"] = std::string(variant_name(options.objective.variant));
  run["train_episodes"] = split.train;
  run["validation_episodes"] = split.validation;
  if (!run.contains("invocations")) run["invocations"] = nlohmann::json::array();
  run["invocations"].push_back(
      {{"command_line", options.command_line}, {"start_time", started}, {"resumed_from", start_step}});
  write_file_atomically(run_dir / "run.json", run.dump(2) + "\n");
  const fs::path metrics_path = run_dir / "metrics.jsonl";
  if (resumed)
    truncate_metrics(metrics_path, start_step);
  else
    write_file_atomically(metrics_path, "");
}

// The console line of a logged step.
std::string progress_line(const StepMetrics& m, int64_t steps, const VariantSpec& spec, bool val, bool diag) {
  std::string line = fmt::format("step {}/{}  lr {:.4g}  loss {:.4g}", m.step, steps, m.lr, m.task_loss);
  if (spec.any()) line += fmt::format("  aux {:.4g}  rho_aux {:.4g}", m.aux_weighted, m.rho_aux);
  if (val) line += fmt::format("  val {:.4g}", m.val_task_loss);
  if (diag)
    line += fmt::format("  residual CKA {:.4g}  erank {:.4g}", m.diag_residual_cka, m.diag_residual_effective_rank);
  return line + fmt::format("  grad {:.4g}  {:.3g} samples/s", m.grad_norm, m.samples_per_s);
}

// One training run, set up in the order train() documents (resume, data, policy, objective,
// optimiser, run files) and stepped until train.steps or the end of the data.
class TrainingRun {
 public:
  explicit TrainingRun(const TrainOptions& options);
  TrainResult run(const std::function<void(const StepMetrics&)>& on_step);

 private:
  void set_up_objective();
  void set_up_optimizer();
  void open_run_files();
  void announce() const;
  void save(int64_t completed);
  // One optimiser step over grad_accum micro-batches; false when the loader ran out first.
  bool step(int64_t step, const std::function<void(const StepMetrics&)>& on_step);
  // The StepSum parts of one micro-batch, [kStepSums] double on the device, after its backward.
  torch::Tensor micro_step(const Batch& batch, int64_t step, int64_t micro);
  void log_step(StepMetrics& m, bool val_now, bool diag_now, const std::function<void(const StepMetrics&)>& on_step);

  const TrainOptions& options_;
  const std::string started_ = utc_now();
  const ProcessPlacement placement_ = placement_from_environment();
  const torch::Device device_;
  ProcessGroup group_;
  const bool main_rank_;
  const fs::path run_dir_;
  const std::optional<CheckpointRead> resumed_;
  const int64_t start_step_;
  std::shared_ptr<const LeRobotDataset> dataset_;
  EpisodeSplit split_;
  std::unique_ptr<PolicyModel> policy_;
  LoaderOptions loader_options_;
  std::optional<Loader> loader_;
  std::optional<ValidationSet> validation_;
  VariantSpec spec_;
  PolicyHook hook_;
  bool diagnose_ = false;
  std::unique_ptr<Teacher> teacher_;
  std::optional<Objective> objective_;
  std::optional<AdamW> optimizer_;
  std::vector<torch::Tensor> trainable_;
  LrScheduleOptions schedule_;
  PolicyProcessor processor_;
  std::ofstream metrics_out_;
  TrainResult result_;
  int64_t samples_per_step_ = 0;
  int64_t saved_step_ = 0;
  nlohmann::json last_metrics_;
  uint64_t batch_chain_ = 0;
  // Set by micro_step for the step's metrics.
  double lambda_align_ = 0, lambda_rank_ = 0;
};

TrainingRun::TrainingRun(const TrainOptions& options)
    : options_(options),
      device_(parse_device(options.device, "train.device", placement_.local_rank)),
      group_(placement_, options.distributed, device_),
      main_rank_(group_.is_main()),
      run_dir_(options.output_dir),
      // Resume or refuse before anything heavy happens.
      resumed_(resume_point(options)),
      start_step_(resumed_ ? resumed_->progress.step : 0) {
  dataset_ = LeRobotDataset::open(options.data.dataset);
  split_ = split_for(options, *dataset_);

  // Policy (from the checkpoint's weights on resume), on the device.
  PolicyOptions policy_options = options.policy;
  if (resumed_) policy_options.pretrained = resumed_->pretrained_model;
  // Any policy form (a run, a checkpoint, an exported or LeRobot folder) starts a fine-tune.
  else if (!policy_options.pretrained.empty())
    policy_options.pretrained = policy_weights_folder(policy_options.pretrained);
  policy_ = make_policy(policy_options);
  policy_->to(device_);
  policy_->module().train();

  loader_options_ = loader_options_for(options, *dataset_, split_, *policy_, group_);
  loader_.emplace(dataset_, loader_options_,
                  resumed_ ? std::optional<LoaderState>(resumed_->progress.loader) : std::nullopt);
  if ((options.val_every > 0 || options.diagnose_every > 0) && main_rank_) {
    LoaderOptions v = loader_options_;
    v.episodes = split_.validation;
    validation_.emplace(dataset_, v, options.val_batches, device_);
  }
  set_up_objective();
  set_up_optimizer();
  processor_ = processor_for(options.policy, loader_options_, loader_->state_dim(), loader_->action_dim(),
                             dataset_->info().fps, dataset_->info().robot_type);
  open_run_files();

  result_.resumed_from = start_step_;
  result_.steps_done = start_step_;
  if (resumed_) result_.last_checkpoint = resumed_->dir;
  samples_per_step_ = group_.world_size() * loader_options_.batch_size * options.grad_accum;
  saved_step_ = start_step_;
  last_metrics_ = resumed_ ? resumed_->progress.metrics : nlohmann::json(nullptr);
  if (resumed_ && !resumed_->progress.batch_chain.empty())
    batch_chain_ = std::stoull(resumed_->progress.batch_chain, nullptr, 16);
}

// The objective and, for the aligning variants and the diagnostics, the teacher.
void TrainingRun::set_up_objective() {
  spec_ = variant_spec(options_.objective.variant);
  hook_ = options_.hook;
  hook_.enabled = spec_.any();
  diagnose_ = options_.diagnose_every > 0;
  const auto& cameras = loader_options_.cameras;
  if (spec_.any() || diagnose_) {
    check(hook_.camera >= 0 && hook_.camera < static_cast<int64_t>(cameras.size()), "hook.camera ", hook_.camera,
          " is not one of the ", cameras.size(), " camera slots");
    check(!cameras[hook_.camera].key.empty(), "hook.camera ", hook_.camera,
          " is an empty camera slot; the objective needs a real camera");
  }
  if (spec_.needs_teacher() || diagnose_) {
    teacher_ = make_teacher(options_.teacher, policy_->image_size());
    teacher_->to(device_);
  }
  if (!spec_.any()) return;
  const auto token_dim = policy_->hook_shape(hook_).second;
  objective_.emplace(options_.objective, token_dim, teacher_ ? teacher_->dim() : 0, loader_->action_dim(), device_);
  if (resumed_) objective_->load_state(resumed_->objective);
  // Every rank updates the probe with the whole step's micro-batch, so all hold one filter.
  if (group_.world_size() > 1 && objective_->probe())
    objective_->probe()->set_reducer([this](std::vector<torch::Tensor>& t) { group_.sum(t); });
}

void TrainingRun::set_up_optimizer() {
  optimizer_.emplace(policy_->trainable_parameters(), options_.optim);
  if (resumed_) optimizer_->load_state(resumed_->optimizer);
  for (const auto& [name, p] : optimizer_->parameters()) trainable_.push_back(p);
  if (!resumed_ && group_.world_size() > 1) {
    // Every rank starts from rank 0's weights (a resumed run loads the same files everywhere).
    std::vector<torch::Tensor> state;
    for (auto& p : policy_->module().parameters()) state.push_back(p);
    for (auto& b : policy_->module().buffers()) state.push_back(b);
    torch::NoGradGuard no_grad;
    group_.broadcast(state);
  }
  schedule_ = resolve_schedule(options_.schedule, options_.steps);
}

void TrainingRun::open_run_files() {
  if (!main_rank_) return;
  write_run_files(options_, split_, group_.world_size(), start_step_, resumed_.has_value(), started_);
  const fs::path metrics_path = run_dir_ / "metrics.jsonl";
  metrics_out_.open(metrics_path, std::ios::app);
  check(metrics_out_.good(), "cannot append to ", metrics_path.string());
}

// Rank 0 speaks for the run; the other ranks report only problems.
void TrainingRun::announce() const {
  if (main_rank_ && start_step_ > 0)
    log_info("train: resuming ", run_dir_.string(), " at step ", start_step_, " of ", options_.steps);
  else if (main_rank_)
    log_info("train: ", variant_name(options_.objective.variant), " run of ", options_.steps, " steps into ",
             run_dir_.string(), " (", group_.world_size(), " x ", loader_options_.batch_size, " x ",
             options_.grad_accum, " samples per step)");
  if (const auto warning = effective_batch_warning(options_, group_.world_size()); main_rank_ && !warning.empty())
    log_warn(warning);
  if (main_rank_ && start_step_ >= options_.steps)
    log_warn("train: ", run_dir_.string(), " already has ", start_step_, " steps (train.steps ", options_.steps,
             "); nothing to do");
}

void TrainingRun::save(int64_t completed) {
  group_.barrier();
  if (main_rank_) {
    const auto optimizer_state = optimizer_->state();
    const auto objective_state = objective_ ? objective_->state() : std::map<std::string, torch::Tensor>{};
    CheckpointWrite what;
    what.policy = policy_.get();
    what.processor = &processor_;
    what.optimizer = &optimizer_state;
    what.objective = objective_ ? &objective_state : nullptr;
    what.progress.step = completed;
    what.progress.loader = loader_->state();
    what.progress.samples_seen = completed * samples_per_step_;
    what.progress.seed = options_.seed;
    what.progress.batch_chain = hash_hex(batch_chain_);
    what.progress.metrics = last_metrics_;
    result_.last_checkpoint = write_checkpoint(run_dir_, what, options_.keep_last);
    log_info("train: checkpoint ", result_.last_checkpoint.string());
  } else {
    result_.last_checkpoint = run_dir_ / "checkpoints" / "last";
  }
  group_.barrier();
  saved_step_ = completed;
}

torch::Tensor TrainingRun::micro_step(const Batch& batch, int64_t step, int64_t micro) {
  // ref: trainer.h: the flow draw is a pure function of (seed, step, micro-batch), the same on
  // every rank; the policy keeps this rank's rows of it.
  auto generator = at::make_generator<at::CPUGeneratorImpl>(
      derive_key({options_.seed, static_cast<uint64_t>(RngStream::kFlow), static_cast<uint64_t>(step),
                  static_cast<uint64_t>(micro), 0}));
  PolicyTrainOutput out = policy_->forward_train(batch, hook_, generator);
  torch::Tensor loss = out.task_loss;
  const auto zero = torch::zeros({}, torch::TensorOptions().dtype(torch::kDouble).device(device_));
  std::vector<torch::Tensor> parts(kStepSums, zero);
  parts[kTask] = out.task_loss.detach();
  if (objective_) {
    torch::Tensor teacher_tokens;
    if (teacher_) teacher_tokens = teacher_->encode(batch.images.select(1, hook_.camera));
    // The probe target: the first action of the chunk, normalised, in its real width.
    const auto target = batch.actions.select(1, 0).narrow(-1, 0, batch.action_dim).to(torch::kFloat);
    AuxTerms terms = objective_->compute(out.hooked, teacher_tokens, target, step);
    loss = loss + terms.weighted.to(loss.scalar_type());
    parts[kAux] = terms.weighted.detach();
    if (terms.losses.align.defined()) parts[kAlign] = terms.losses.align.detach();
    if (terms.losses.rank.defined()) parts[kRank] = terms.losses.rank.detach();
    parts[kRho] = Objective::pressure(terms, out.task_loss);
    if (terms.h_shape.defined()) parts[kHShape] = terms.h_shape;
    if (terms.removed_energy.defined()) parts[kRemoved] = terms.removed_energy;
    if (terms.probe_mse.defined()) parts[kProbeMse] = terms.probe_mse;
    lambda_align_ = terms.lambda_align;
    lambda_rank_ = terms.lambda_rank;
  }
  for (auto& p : parts) p = p.to(torch::kDouble).reshape({});
  auto stacked = torch::stack(parts);
  (loss / static_cast<double>(options_.grad_accum)).backward();
  return stacked;
}

bool TrainingRun::step(int64_t step, const std::function<void(const StepMetrics&)>& on_step) {
  const auto t0 = std::chrono::steady_clock::now();
  optimizer_->zero_grad();
  // The step's metrics are summed on the device (StepSum) and read back once, after the
  // backward passes: one host synchronisation per step.
  auto sums = torch::zeros({kStepSums}, torch::TensorOptions().dtype(torch::kDouble).device(device_));
  std::vector<torch::Tensor> micro_losses;  // (task, aux) of each micro-batch, for the finite check
  uint64_t step_hash = 0;
  for (int64_t micro = 0; micro < options_.grad_accum; ++micro) {
    auto next = loader_->next();
    if (!next) return false;
    step_hash = batch_hash(*next, step_hash);
    batch_chain_ = batch_hash(*next, batch_chain_);
    const auto parts = micro_step(next->to(device_, loader_options_.pin_memory), step, micro);
    sums += parts;
    micro_losses.push_back(parts.index({torch::indexing::Slice(kTask, kAux + 1)}));
  }
  group_.average_gradients(trainable_);
  const auto grad_norm_tensor = optimizer_->clip_gradients();
  // The one read from the device: the sums, each micro-batch's losses and the gradient norm.
  const auto host = torch::cat({sums, torch::cat(micro_losses), grad_norm_tensor.to(torch::kDouble).reshape({1})})
                        .to(torch::kCPU)
                        .contiguous();
  const double* values = host.data_ptr<double>();
  for (int64_t micro = 0; micro < options_.grad_accum; ++micro) {
    const double task = values[kStepSums + 2 * micro], aux = values[kStepSums + 2 * micro + 1];
    check(std::isfinite(task) && std::isfinite(aux), "train: non-finite loss at step ", step, " (micro-batch ", micro,
          ": task ", task, ", aux ", aux, ")",
          result_.last_checkpoint.empty() ? std::string()
                                          : "; the last checkpoint " + result_.last_checkpoint.string() + " is intact");
  }
  const double lr = options_.optim.lr * learning_rate(schedule_, step) / schedule_.peak_lr;
  optimizer_->step(lr);
  result_.steps_done = step + 1;

  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const bool last = step + 1 == options_.steps;
  const bool val_now = validation_ && options_.val_every > 0 && (step % options_.val_every == 0 || last);
  const bool diag_now = validation_ && diagnose_ && (step % options_.diagnose_every == 0 || last);
  if (step % options_.log_every == 0 || last || val_now || diag_now) {
    std::vector<double> means(values, values + kStepSums);
    for (double& m : means) m /= static_cast<double>(options_.grad_accum);
    means = group_.mean(means);  // the same steps on every rank
    StepMetrics m;
    m.step = step;
    m.lr = lr;
    m.task_loss = means[kTask];
    m.aux_weighted = means[kAux];
    m.lambda_align = lambda_align_;
    m.lambda_rank = lambda_rank_;
    if (spec_.align) {
      m.align = means[kAlign];
      m.align_cosine = -means[kAlign];
    }
    if (spec_.filter) {
      m.removed_energy = means[kRemoved];
      m.probe_mse = means[kProbeMse];
    }
    if (spec_.rank) {
      m.rank = means[kRank];
      m.h_shape = means[kHShape];
    }
    if (spec_.any()) m.rho_aux = means[kRho];
    m.batch_hash = hash_hex(step_hash);
    m.batch_chain = hash_hex(batch_chain_);
    m.grad_norm = values[host.numel() - 1];
    m.samples_per_s = seconds > 0 ? static_cast<double>(samples_per_step_) / seconds : 0;
    log_step(m, val_now, diag_now, on_step);
  }
  if ((step + 1) % options_.save_every == 0) save(step + 1);
  return true;
}

// Adds the validation loss and diagnostics that are due, then records the step: the result,
// metrics.jsonl and the console (rank 0).
void TrainingRun::log_step(StepMetrics& m, bool val_now, bool diag_now,
                           const std::function<void(const StepMetrics&)>& on_step) {
  if (val_now) m.val_task_loss = validation_->task_loss(*policy_, options_.seed);
  if (diag_now) {
    const Diagnostics d = validation_->diagnostics(*policy_, *teacher_, hook_, options_.seed);
    m.diag_probe_r2 = d.probe_r2;
    m.diag_residual_cka = d.residual_cka;
    m.diag_residual_effective_rank = d.residual_effective_rank;
    m.diag_h_shape = d.h_shape;
  }
  last_metrics_ = m.to_json();
  result_.logged.push_back(m);
  if (!main_rank_) return;
  metrics_out_ << last_metrics_.dump() << "\n";
  metrics_out_.flush();
  log_info(progress_line(m, options_.steps, spec_, val_now, diag_now));
  if (on_step) on_step(m);
}

TrainResult TrainingRun::run(const std::function<void(const StepMetrics&)>& on_step) {
  announce();
  for (int64_t s = start_step_; s < options_.steps; ++s) {
    if (!step(s, on_step)) {
      if (main_rank_) log_info("train: the loader's data.epochs (", loader_options_.epochs, ") ran out at step ", s);
      break;
    }
  }
  if (result_.steps_done > saved_step_) save(result_.steps_done);
  return result_;
}

}  // namespace

TrainResult train(const TrainOptions& options, const std::function<void(const StepMetrics&)>& on_step) {
  validate(options);
  return TrainingRun(options).run(on_step);
}

}  // namespace fibertune
