// `fibertune model dump`: one pi0.5 training pass and one sampling run on inputs given in a
// safetensors file, every output written to another: what a user porting a checkpoint compares,
// tensor by tensor, against the same case run through LeRobot (docs/parity_dump.md).
#include <fmt/format.h>
#include <torch/torch.h>

#include <string>

#include "commands.h"
#include "core/error.h"
#include "models/configs.h"
#include "models/pi05.h"
#include "models/pi05_weights.h"
#include "nn/tensor_file.h"
#include "tensor_dump.h"

namespace fibertune::cli {
namespace {

struct DumpArgs {
  std::string policy = "pi05-tiny";
  std::string weights, in, out;
  int64_t hook_layer = -1;
  int64_t hook_camera = 0;
  int64_t num_steps = 0;
};

// The schema pi05_config_from_json reads (models/configs.h), for --help.
constexpr const char* kConfigSchema =
    "A config JSON gives any of: chunk_size, max_action_dim, max_state_dim, tokenizer_max_length,\n"
    "num_inference_steps, min_period, max_period, hook_layer (HF hidden_states index), num_cameras, name,\n"
    "  vision   {image_size, patch_size, width, depth, heads, mlp}\n"
    "  language {width, depth, heads, kv_heads, head_dim, mlp, vocab}\n"
    "  expert   {width, depth, heads, kv_heads, head_dim, mlp, vocab: 0, adarms_cond_dim: width}\n"
    "over a base: \"fibertune_config\" (a named config) when present, else pi05 (a LeRobot config.json's\n"
    "paligemma_variant gemma_2b + action_expert_variant gemma_300m). The expert shares the VLM's attention\n"
    "layout (depth, heads, kv_heads, head_dim). `fibertune model config NAME` prints every dimension.";

Pi05Config dump_config(const DumpArgs& a) {
  Pi05Config config = pi05_config_named_or_file(a.policy);
  check(a.num_steps >= 0, "model dump: --num-steps must be 0 (the config's) or positive, got ", a.num_steps);
  if (a.num_steps > 0) config.num_inference_steps = a.num_steps;
  return config;
}

void run_dump(const DumpArgs& a) {
  const Pi05Config config = dump_config(a);
  Pi05 model(config);
  load_pi05_weights(*model, a.weights);
  model->eval();

  const TensorDump in(a.in);
  const int64_t s = config.vision.image_size, h = config.chunk_size, adim = config.max_action_dim;
  const auto images = in.get("in.images", {-1, -1, 3, s, s}, "[B, C, 3, H, W] in [-1, 1]").to(torch::kFloat);
  const int64_t b = images.size(0), c = images.size(1);
  Pi05Observation obs{images, in.get_integer("in.image_masks", {b, c}, "[B, C]").to(torch::kBool),
                      in.get_integer("in.tokens", {b, config.tokenizer_max_length}, "[B, L]").to(torch::kLong),
                      in.get_integer("in.token_masks", {b, config.tokenizer_max_length}, "[B, L]").to(torch::kBool)};
  const auto actions = in.get("in.actions", {b, h, adim}, "[B, H, A] (normalised, zero-padded)").to(torch::kFloat);
  const auto noise = in.get("in.noise", {b, h, adim}, "[B, H, A]").to(torch::kFloat);
  const auto time = in.get("in.time", {b}, "[B]").to(torch::kFloat);
  const auto sample_noise = in.get("in.sample_noise", {b, h, adim}, "[B, H, A]").to(torch::kFloat);
  const int64_t action_dim = in.has("in.action_dim") ? in.get_integer("in.action_dim", {}, "[]").item<int64_t>() : adim;

  const FiberTuneHook hook{true, a.hook_layer, a.hook_camera};
  torch::NoGradGuard no_grad;
  const auto train = model->forward_train(obs, actions, action_dim, hook, {noise, time});
  // ref: LeRobot PI05Pytorch.forward: F.mse_loss(u_t, v_t, reduction="none") with u_t = noise -
  // actions, over every padded action dimension (the policy slices and averages afterwards).
  const auto loss = (noise - actions - train.v_t).pow(2);
  const auto sampled = model->sample_actions(obs, sample_noise);
  save_tensors(
      a.out, {{"out.v_t", train.v_t}, {"out.loss", loss}, {"out.hook", train.hooked}, {"out.sample_actions", sampled}},
      {{"config", config.name},
       {"hook_layer", std::to_string(a.hook_layer < 0 ? config.hook_layer : a.hook_layer)},
       {"hook_camera", std::to_string(a.hook_camera)},
       {"num_steps", std::to_string(config.num_inference_steps)},
       {"action_dim", std::to_string(action_dim)}});
}

}  // namespace

void register_model_dump(CLI::App& app, Action& action) {
  static DumpArgs args;
  auto* model = app.get_subcommand("model");
  auto* d = model->add_subcommand(
      "dump",
      "Run one pi0.5 training pass and sample_actions on given inputs and write every output (parity with LeRobot)");
  d->footer(
      "Inputs (--in; float32 unless said): in.images [B, C, 3, H, W] in [-1, 1], in.image_masks [B, C] (U8/BOOL),\n"
      "in.tokens [B, L] (I64), in.token_masks [B, L] (U8/BOOL), in.actions [B, H, A] (normalised, zero-padded),\n"
      "in.noise [B, H, A], in.time [B], in.sample_noise [B, H, A], optionally in.action_dim [] (I64; default A).\n"
      "Outputs (--out): out.v_t [B, H, A]; out.loss [B, H, A], (noise - actions - v_t)^2 per element as LeRobot's\n"
      "forward computes it before slicing to the real action dims; out.hook [B, T, d], the hooked camera's image\n"
      "tokens at the hook layer (HF hidden_states[L] of the prefix); out.sample_actions [B, H, A], Euler sampling\n"
      "from in.sample_noise. H, A, L and the image side come from --policy (docs/parity_dump.md).\n" +
      std::string(kConfigSchema));
  d->add_option("--policy", args.policy, "Named config (pi05, pi05-tiny, pi05-mini) or a config JSON")
      ->capture_default_str();
  d->add_option("--weights", args.weights, "safetensors file or sharded index, lerobot/pi05_base names")->required();
  d->add_option("--in", args.in, "Input case (safetensors)")->required();
  d->add_option("--out", args.out, "Output file (safetensors, written atomically)")->required();
  d->add_option("--hook-layer", args.hook_layer, "HF hidden_states index of the hook (-1: the config's)")
      ->capture_default_str();
  d->add_option("--hook-camera", args.hook_camera, "Camera slot of the hook")->capture_default_str();
  d->add_option("--num-steps", args.num_steps, "Euler steps of sample_actions (0: the config's)")
      ->capture_default_str();
  d->callback([&action] { action = [] { run_dump(args); }; });
}

void register_model_config(CLI::App& app, Action& action) {
  static std::string config = "pi05-tiny";
  auto* c = app.get_subcommand("model")->add_subcommand(
      "config", "Print every dimension of a pi0.5 config as JSON (a starting point for --config / --policy files)");
  c->footer(kConfigSchema);
  c->add_option("config", config, "Named config (pi05, pi05-tiny, pi05-mini) or a config JSON")->capture_default_str();
  c->callback([&action] {
    action = [] { fmt::print("{}\n", pi05_config_to_json(pi05_config_named_or_file(config)).dump(2)); };
  });
}

}  // namespace fibertune::cli
