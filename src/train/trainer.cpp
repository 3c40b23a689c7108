// The training loop (train/trainer.h).
#include "train/trainer.h"

#include <ATen/CPUGeneratorImpl.h>
#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <ctime>
#include <fstream>
#include <iomanip>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/json_file.h"
#include "core/log.h"
#include "data/batch_hash.h"
#include "data/delta_actions.h"
#include "data/lerobot_dataset.h"
#include "data/sampler.h"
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
  std::ostringstream out;
  out << std::put_time(&tm, "%Y-%m-%dT%H:%M:%SZ");
  return out.str();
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
  check(!slots.empty(), "data.camera_keys: the dataset ", data.dataset.string(), " has no camera, and the policy needs one");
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

}  // namespace

TrainResult train(const TrainOptions& options, const std::function<void(const StepMetrics&)>& on_step) {
  validate(options);
  const auto started = utc_now();
  const ProcessPlacement placement = placement_from_environment();
  const torch::Device device = parse_device(options.device, "train.device", placement.local_rank);
  ProcessGroup group(placement, options.distributed, device);
  const bool main_rank = group.is_main();
  const fs::path run_dir = options.output_dir;

  // Resume or refuse before anything heavy happens.
  std::optional<CheckpointRead> resumed;
  const fs::path last_link = run_dir / "checkpoints" / "last";
  // symlink_status: a dangling `last` is a damaged run, refused by resolve_checkpoint, not an empty
  // folder to start afresh in (which would rewrite the run's config.toml and metrics.jsonl).
  if (fs::exists(fs::symlink_status(last_link))) {
    const fs::path step_dir = resolve_checkpoint(run_dir);
    check(options.resume, "train.resume=false, but ", run_dir.string(), " already holds the checkpoint ",
          step_dir.string(), " (remove it, pick another train.output_dir, or resume)");
    resumed = read_checkpoint(step_dir, /*training_state=*/true);
    check(resumed->progress.seed == options.seed, "train.seed ", options.seed, " differs from the seed ",
          resumed->progress.seed, " of the checkpoint ", resumed->dir.string());
  }
  const int64_t start_step = resumed ? resumed->progress.step : 0;

  // Data.
  std::shared_ptr<const LeRobotDataset> dataset = LeRobotDataset::open(options.data.dataset);
  EpisodeSplit split;
  if (options.data.val_fraction > 0) {
    SplitOptions split_options;
    split_options.validation_fraction = options.data.val_fraction;
    split_options.seed = options.data.loader.seed;
    split = split_episodes(dataset->episodes(), split_options);
  }

  // Policy (from the checkpoint's weights on resume), on the device.
  PolicyOptions policy_options = options.policy;
  if (resumed) policy_options.pretrained = resumed->pretrained_model;
  // Any policy form (a run, a checkpoint, an exported or LeRobot folder) starts a fine-tune.
  else if (!policy_options.pretrained.empty()) policy_options.pretrained = policy_weights_folder(policy_options.pretrained);
  std::unique_ptr<Policy> policy = make_policy(policy_options);
  policy->to(device);
  policy->module().train();

  LoaderOptions loader_options = options.data.loader;
  loader_options.world_size = group.world_size();
  loader_options.rank = group.rank();
  loader_options.episodes = split.train;
  loader_options.cameras = camera_slots(options.data, *dataset, policy->max_cameras());
  loader_options.image_size = policy->image_size();
  loader_options.action_horizon = policy->horizon();
  loader_options.max_state_dim = policy->max_state_dim();
  loader_options.max_action_dim = policy->max_action_dim();
  loader_options.stats = dataset->stats();
  if (!loader_options.delta_action_dims.empty())
    loader_options.stats[loader_options.action_key] =
        delta_action_stats(*dataset, split.train, loader_options.state_key, loader_options.action_key,
                           loader_options.action_horizon, loader_options.delta_action_dims);
  if (options.data.augment.enabled) loader_options.image_transform = openpi_augment_transform(options.data.augment);
  Loader loader(dataset, loader_options,
                resumed ? std::optional<LoaderState>(resumed->progress.loader) : std::nullopt);
  std::optional<ValidationSet> validation;
  if ((options.val_every > 0 || options.diagnose_every > 0) && main_rank) {
    LoaderOptions v = loader_options;
    v.episodes = split.validation;
    validation.emplace(dataset, v, options.val_batches, device);
  }

  // The objective and, for the aligning variants, the teacher.
  const VariantSpec spec = variant_spec(options.objective.variant);
  PolicyHook hook = options.hook;
  hook.enabled = spec.any();
  const bool diagnose = options.diagnose_every > 0;
  if (spec.any() || diagnose) {
    check(hook.camera >= 0 && hook.camera < static_cast<int64_t>(loader_options.cameras.size()), "hook.camera ",
          hook.camera, " is not one of the ", loader_options.cameras.size(), " camera slots");
    check(!loader_options.cameras[hook.camera].key.empty(), "hook.camera ", hook.camera,
          " is an empty camera slot; the objective needs a real camera");
  }
  std::unique_ptr<Teacher> teacher;
  if (spec.needs_teacher() || diagnose) {
    teacher = make_teacher(options.teacher, policy->image_size());
    teacher->to(device);
  }
  std::optional<Objective> objective;
  if (spec.any()) {
    const auto [tokens, token_dim] = policy->hook_shape(hook);
    (void)tokens;
    objective.emplace(options.objective, token_dim, teacher ? teacher->dim() : 0, loader.action_dim(), device);
    if (resumed) objective->load_state(resumed->objective);
    // Every rank updates the probe with the whole step's micro-batch, so all hold one filter.
    if (group.world_size() > 1 && objective->probe())
      objective->probe()->set_reducer([&group](std::vector<torch::Tensor>& t) { group.sum(t); });
  }

  // Optimiser and schedule.
  AdamW optimizer(policy->trainable_parameters(), options.optim);
  if (resumed) optimizer.load_state(resumed->optimizer);
  std::vector<torch::Tensor> trainable;
  for (const auto& [name, p] : optimizer.parameters()) trainable.push_back(p);
  if (!resumed && group.world_size() > 1) {
    // Every rank starts from rank 0's weights (a resumed run loads the same files everywhere).
    std::vector<torch::Tensor> state;
    for (auto& p : policy->module().parameters()) state.push_back(p);
    for (auto& b : policy->module().buffers()) state.push_back(b);
    torch::NoGradGuard no_grad;
    group.broadcast(state);
  }
  const LrScheduleOptions schedule = resolve_schedule(options.schedule, options.steps);
  const auto lr_at = [&](int64_t step) {
    return options.optim.lr * learning_rate(schedule, step) / schedule.peak_lr;
  };

  // What inference needs besides the weights.
  PolicyProcessor processor;
  processor.policy = options.policy;
  processor.policy.pretrained.clear();
  processor.cameras = loader_options.cameras;
  processor.image_size = loader_options.image_size;
  processor.state_key = loader_options.state_key;
  processor.action_key = loader_options.action_key;
  processor.state_dim = loader.state_dim();
  processor.action_dim = loader.action_dim();
  processor.state_norm = loader_options.state_norm;
  processor.action_norm = loader_options.action_norm;
  processor.delta_action_dims = loader_options.delta_action_dims;
  if (auto it = loader_options.stats.find(processor.state_key); it != loader_options.stats.end())
    processor.state_stats = it->second;
  if (auto it = loader_options.stats.find(processor.action_key); it != loader_options.stats.end())
    processor.action_stats = it->second;
  processor.fps = dataset->info().fps;
  processor.robot_type = dataset->info().robot_type;

  // Run files.
  const fs::path metrics_path = run_dir / "metrics.jsonl";
  if (main_rank) {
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
    run["world_size"] = group.world_size();
    run["variant"] = std::string(variant_name(options.objective.variant));
    run["train_episodes"] = split.train;
    run["validation_episodes"] = split.validation;
    if (!run.contains("invocations")) run["invocations"] = nlohmann::json::array();
    run["invocations"].push_back(
        {{"command_line", options.command_line}, {"start_time", started}, {"resumed_from", start_step}});
    write_file_atomically(run_dir / "run.json", run.dump(2) + "\n");
    if (resumed)
      truncate_metrics(metrics_path, start_step);
    else
      write_file_atomically(metrics_path, "");
  }
  std::ofstream metrics_out;
  if (main_rank) {
    metrics_out.open(metrics_path, std::ios::app);
    check(metrics_out.good(), "cannot append to ", metrics_path.string());
  }

  TrainResult result;
  result.resumed_from = start_step;
  result.steps_done = start_step;
  if (resumed) result.last_checkpoint = resumed->dir;
  // Rank 0 speaks for the run; the other ranks report only problems.
  if (main_rank && start_step > 0)
    log_info("train: resuming ", run_dir.string(), " at step ", start_step, " of ", options.steps);
  else if (main_rank)
    log_info("train: ", variant_name(options.objective.variant), " run of ", options.steps, " steps into ",
             run_dir.string(), " (", group.world_size(), " x ", loader_options.batch_size, " x ",
             options.grad_accum, " samples per step)");
  if (const auto warning = effective_batch_warning(options, group.world_size()); main_rank && !warning.empty())
    log_warn(warning);
  if (main_rank && start_step >= options.steps)
    log_warn("train: ", run_dir.string(), " already has ", start_step, " steps (train.steps ", options.steps,
             "); nothing to do");

  const int64_t samples_per_step = group.world_size() * loader_options.batch_size * options.grad_accum;
  int64_t saved_step = start_step;
  nlohmann::json last_metrics = resumed ? resumed->progress.metrics : nlohmann::json(nullptr);
  uint64_t batch_chain =
      resumed && !resumed->progress.batch_chain.empty() ? std::stoull(resumed->progress.batch_chain, nullptr, 16) : 0;
  const auto save = [&](int64_t completed) {
    group.barrier();
    if (main_rank) {
      const auto optimizer_state = optimizer.state();
      const auto objective_state = objective ? objective->state() : std::map<std::string, torch::Tensor>{};
      CheckpointWrite what;
      what.policy = policy.get();
      what.processor = &processor;
      what.optimizer = &optimizer_state;
      what.objective = objective ? &objective_state : nullptr;
      what.progress.step = completed;
      what.progress.loader = loader.state();
      what.progress.samples_seen = completed * samples_per_step;
      what.progress.seed = options.seed;
      what.progress.batch_chain = hash_hex(batch_chain);
      what.progress.metrics = last_metrics;
      result.last_checkpoint = write_checkpoint(run_dir, what, options.keep_last);
      log_info("train: checkpoint ", result.last_checkpoint.string());
    } else {
      result.last_checkpoint = run_dir / "checkpoints" / "last";
    }
    group.barrier();
    saved_step = completed;
  };

  bool out_of_data = false;
  for (int64_t step = start_step; step < options.steps; ++step) {
    const auto t0 = std::chrono::steady_clock::now();
    optimizer.zero_grad();
    // The step's metrics are summed on the device (StepSum) and read back once, after the
    // backward passes: one host synchronisation per step.
    auto sums = torch::zeros({kStepSums}, torch::TensorOptions().dtype(torch::kDouble).device(device));
    std::vector<torch::Tensor> micro_losses;  // (task, aux) of each micro-batch, for the finite check
    uint64_t step_hash = 0;
    double lambda_align = 0, lambda_rank = 0;
    for (int64_t micro = 0; micro < options.grad_accum; ++micro) {
      auto next = loader.next();
      if (!next) {
        out_of_data = true;
        break;
      }
      step_hash = batch_hash(*next, step_hash);
      batch_chain = batch_hash(*next, batch_chain);
      const Batch batch = next->to(device, loader_options.pin_memory);
      // ref: trainer.h: the flow draw is a pure function of (seed, step, micro-batch, rank).
      auto generator = at::make_generator<at::CPUGeneratorImpl>(
          derive_key({options.seed, static_cast<uint64_t>(RngStream::kFlow), static_cast<uint64_t>(step),
                      static_cast<uint64_t>(micro), static_cast<uint64_t>(group.rank())}));
      PolicyTrainOutput out = policy->forward_train(batch, hook, generator);
      torch::Tensor loss = out.task_loss;
      std::vector<torch::Tensor> parts(kStepSums, torch::zeros({}, sums.options()));
      parts[kTask] = out.task_loss.detach();
      if (objective) {
        torch::Tensor teacher_tokens;
        if (teacher) teacher_tokens = teacher->encode(batch.images.select(1, hook.camera));
        // The probe target: the first action of the chunk, normalised, in its real width.
        const auto target = batch.actions.select(1, 0).narrow(-1, 0, batch.action_dim).to(torch::kFloat);
        AuxTerms terms = objective->compute(out.hooked, teacher_tokens, target, step);
        loss = loss + terms.weighted.to(loss.scalar_type());
        parts[kAux] = terms.weighted.detach();
        if (terms.losses.align.defined()) parts[kAlign] = terms.losses.align.detach();
        if (terms.losses.rank.defined()) parts[kRank] = terms.losses.rank.detach();
        parts[kRho] = Objective::pressure(terms, out.task_loss);
        if (terms.h_shape.defined()) parts[kHShape] = terms.h_shape;
        if (terms.removed_energy.defined()) parts[kRemoved] = terms.removed_energy;
        if (terms.probe_mse.defined()) parts[kProbeMse] = terms.probe_mse;
        lambda_align = terms.lambda_align;
        lambda_rank = terms.lambda_rank;
      }
      for (auto& p : parts) p = p.to(torch::kDouble).reshape({});
      sums += torch::stack(parts);
      micro_losses.push_back(torch::stack({parts[kTask], parts[kAux]}));
      (loss / static_cast<double>(options.grad_accum)).backward();
    }
    if (out_of_data) {
      if (main_rank) log_info("train: the loader's data.epochs (", loader_options.epochs, ") ran out at step ", step);
      break;
    }
    group.average_gradients(trainable);
    const auto grad_norm_tensor = optimizer.clip_gradients();
    // The one read from the device: the sums, each micro-batch's losses and the gradient norm.
    const auto host = torch::cat({sums, torch::cat(micro_losses), grad_norm_tensor.to(torch::kDouble).reshape({1})})
                          .to(torch::kCPU)
                          .contiguous();
    const double* values = host.data_ptr<double>();
    for (int64_t micro = 0; micro < options.grad_accum; ++micro) {
      const double task = values[kStepSums + 2 * micro], aux = values[kStepSums + 2 * micro + 1];
      check(std::isfinite(task) && std::isfinite(aux), "train: non-finite loss at step ", step, " (micro-batch ",
            micro, ": task ", task, ", aux ", aux, ")",
            result.last_checkpoint.empty() ? std::string() : "; the last checkpoint " +
                                                                 result.last_checkpoint.string() + " is intact");
    }
    const double grad_norm = values[host.numel() - 1];
    const double lr = lr_at(step);
    optimizer.step(lr);
    result.steps_done = step + 1;

    const double n = static_cast<double>(options.grad_accum);
    std::vector<double> means(values, values + kStepSums);
    for (double& m : means) m /= n;
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const bool last = step + 1 == options.steps;
    const bool val_now = validation && options.val_every > 0 && (step % options.val_every == 0 || last);
    const bool diag_now = validation && diagnose && (step % options.diagnose_every == 0 || last);
    const bool log_now = step % options.log_every == 0 || last || val_now || diag_now;
    if (log_now) means = group.mean(means);  // the same steps on every rank
    if (log_now) {
      StepMetrics m;
      m.step = step;
      m.lr = lr;
      m.task_loss = means[kTask];
      m.aux_weighted = means[kAux];
      m.lambda_align = lambda_align;
      m.lambda_rank = lambda_rank;
      if (spec.align) {
        m.align = means[kAlign];
        m.align_cosine = -means[kAlign];
      }
      if (spec.filter) {
        m.removed_energy = means[kRemoved];
        m.probe_mse = means[kProbeMse];
      }
      m.batch_hash = hash_hex(step_hash);
      m.batch_chain = hash_hex(batch_chain);
      if (spec.rank) {
        m.rank = means[kRank];
        m.h_shape = means[kHShape];
      }
      if (spec.any()) m.rho_aux = means[kRho];
      m.grad_norm = grad_norm;
      m.samples_per_s = seconds > 0 ? static_cast<double>(samples_per_step) / seconds : 0;
      if (val_now) m.val_task_loss = validation->task_loss(*policy, options.seed);
      if (diag_now) {
        const Diagnostics d = validation->diagnostics(*policy, *teacher, hook, options.seed);
        m.diag_probe_r2 = d.probe_r2;
        m.diag_residual_cka = d.residual_cka;
        m.diag_residual_effective_rank = d.residual_effective_rank;
        m.diag_h_shape = d.h_shape;
      }
      last_metrics = m.to_json();
      result.logged.push_back(m);
      if (main_rank) {
        metrics_out << last_metrics.dump() << "\n";
        metrics_out.flush();
        std::ostringstream line;
        line << std::setprecision(4) << "step " << step << "/" << options.steps << "  lr " << lr << "  loss "
             << m.task_loss;
        if (spec.any()) line << "  aux " << m.aux_weighted << "  rho_aux " << m.rho_aux;
        if (val_now) line << "  val " << m.val_task_loss;
        if (diag_now) line << "  residual CKA " << m.diag_residual_cka << "  erank " << m.diag_residual_effective_rank;
        line << "  grad " << grad_norm << "  " << std::setprecision(3) << m.samples_per_s << " samples/s";
        log_info(line.str());
        if (on_step) on_step(m);
      }
    }
    if ((step + 1) % options.save_every == 0) save(step + 1);
  }
  if (result.steps_done > saved_step) save(result.steps_done);
  return result;
}

}  // namespace fibertune
