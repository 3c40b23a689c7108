#include "models/pi05.h"

#include <ATen/CPUGeneratorImpl.h>

#include <cmath>

#include "core/error.h"
#include "nn/recompute.h"
#include "nn/shape_of.h"

namespace fibertune {
namespace {

std::vector<torch::Tensor> params_of(std::initializer_list<torch::nn::Module*> modules) {
  std::vector<torch::Tensor> out;
  for (auto* m : modules) {
    for (auto& p : m->parameters()) out.push_back(p);
  }
  return out;
}

}  // namespace

Pi05Observation Pi05Observation::to(const torch::Device& device) const {
  return {images.to(device), image_masks.to(device), tokens.to(device), token_masks.to(device)};
}

at::Generator make_generator(uint64_t seed) { return at::make_generator<at::CPUGeneratorImpl>(seed); }

FlowSample draw_flow_sample(int64_t batch, int64_t horizon, int64_t action_dim, at::Generator& generator) {
  const auto f32 = torch::TensorOptions().dtype(torch::kFloat);
  FlowSample s;
  s.noise = torch::randn({batch, horizon, action_dim}, generator, f32);
  // Beta(1.5, 1) has CDF x^1.5, so U^(1/1.5) is an exact draw. ref: openpi pi0.py sample_beta
  const auto u = torch::rand({batch}, generator, f32);
  s.time = u.pow(1.0 / 1.5) * 0.999 + 0.001;
  return s;
}

PaliGemmaModelImpl::PaliGemmaModelImpl(const Pi05Config& config) {
  vision_tower = register_module("vision_tower", SiglipVisionModel(config.vision));
  multi_modal_projector =
      register_module("multi_modal_projector", MultiModalProjector(config.vision.width, config.language.width));
  language_model = register_module("language_model", GemmaModel(config.language));
}

PaliGemmaImpl::PaliGemmaImpl(const Pi05Config& config) { model = register_module("model", PaliGemmaModel(config)); }

GemmaExpertImpl::GemmaExpertImpl(const GemmaOptions& options) { model = register_module("model", GemmaModel(options)); }

PaliGemmaWithExpertImpl::PaliGemmaWithExpertImpl(const Pi05Config& config) {
  paligemma = register_module("paligemma", PaliGemma(config));
  gemma_expert = register_module("gemma_expert", GemmaExpert(config.expert));
}

Pi05Impl::Pi05Impl(const Pi05Config& config_) : config(config_) {
  check(config.language.vocab > 0, config.name, ": the language model needs a token embedding");
  check(config.expert.adarms_cond_dim == config.expert.width, config.name,
        ": the expert's adaRMS conditioning width must equal its width");
  check(config.language.depth == config.expert.depth, config.name, ": VLM depth ", config.language.depth,
        " != expert depth ", config.expert.depth, " (the two stacks advance in lockstep)");
  check(config.hook_layer >= 0 && config.hook_layer < config.language.depth, config.name, ": hook layer ",
        config.hook_layer, " outside [0, ", config.language.depth, ")");
  paligemma_with_expert = register_module("paligemma_with_expert", PaliGemmaWithExpert(config));
  const int64_t we = config.expert.width;
  action_in_proj = register_module("action_in_proj", torch::nn::Linear(config.max_action_dim, we));
  action_out_proj = register_module("action_out_proj", torch::nn::Linear(we, config.max_action_dim));
  time_mlp_in = register_module("time_mlp_in", torch::nn::Linear(we, we));
  time_mlp_out = register_module("time_mlp_out", torch::nn::Linear(we, we));
}

void Pi05Impl::check_observation(const Pi05Observation& obs) const {
  const int64_t s = config.vision.image_size;
  check(obs.images.defined() && obs.images.dim() == 5 && obs.images.size(2) == 3 && obs.images.size(3) == s &&
            obs.images.size(4) == s,
        config.name, ": images must be [B, C, 3, ", s, ", ", s, "], got ", shape_of(obs.images));
  const int64_t b = obs.images.size(0), c = obs.images.size(1);
  check(obs.image_masks.defined() && obs.image_masks.scalar_type() == torch::kBool &&
            obs.image_masks.sizes() == torch::IntArrayRef({b, c}),
        config.name, ": image_masks must be bool [", b, ", ", c, "], got ", shape_of(obs.image_masks));
  check(obs.tokens.defined() && obs.tokens.dim() == 2 && obs.tokens.size(0) == b &&
            obs.tokens.scalar_type() == torch::kLong,
        config.name, ": tokens must be int64 [", b, ", L], got ", shape_of(obs.tokens));
  check(obs.token_masks.defined() && obs.token_masks.scalar_type() == torch::kBool &&
            obs.token_masks.sizes() == obs.tokens.sizes(),
        config.name, ": token_masks must be bool ", obs.tokens.sizes(), ", got ", shape_of(obs.token_masks));
}

torch::Tensor Pi05Impl::embed_images(const torch::Tensor& images) {
  const int64_t b = images.size(0), c = images.size(1);
  auto& pg = *paligemma_with_expert->paligemma->model;
  const auto flat = images.reshape({b * c, 3, images.size(3), images.size(4)});
  auto tokens = pg.multi_modal_projector(pg.vision_tower(flat, gradient_checkpointing));  // [B C, T, W]
  // Image tokens enter the LM unscaled. ref: pi05_lerobot.md 1.1 (transformers >= 5.4)
  tokens = tokens.to(language_model().embed_tokens->weight.scalar_type());
  return tokens.reshape({b, c * tokens.size(1), tokens.size(2)});
}

std::pair<torch::Tensor, torch::Tensor> Pi05Impl::embed_prefix(const Pi05Observation& obs) {
  const auto images = embed_images(obs.images);
  const int64_t t_img = config.vision.num_patches();
  const auto image_valid = obs.image_masks.unsqueeze(-1).expand({-1, -1, t_img}).reshape({obs.images.size(0), -1});
  const auto text = language_model().embed(obs.tokens);
  return {torch::cat({images, text}, 1), torch::cat({image_valid, obs.token_masks}, 1)};
}

torch::Tensor Pi05Impl::time_conditioning(const torch::Tensor& time) {
  const int64_t w = config.expert.width;
  // sincos in float64 as LeRobot's create_sinusoidal_pos_embedding, then the time's dtype.
  const auto f64 = torch::TensorOptions().dtype(torch::kDouble).device(time.device());
  const auto fraction = torch::linspace(0.0, 1.0, w / 2, f64);
  const auto period = config.min_period * torch::pow(config.max_period / config.min_period, fraction);
  const auto scaling = 1.0 / period * 2.0 * M_PI;
  const auto arg = scaling.unsqueeze(0) * time.to(torch::kDouble).unsqueeze(1);  // [B, W/2]
  const auto emb = torch::cat({arg.sin(), arg.cos()}, 1).to(time_mlp_in->weight.scalar_type());
  return torch::silu(nn::linear_as(time_mlp_out, torch::silu(nn::linear_as(time_mlp_in, emb))));
}

torch::Tensor Pi05Impl::velocity(const torch::Tensor& suffix_hidden, const torch::Tensor& cond, Pi05Trace* trace) {
  const auto out = expert().norm(suffix_hidden, cond).y;
  if (trace != nullptr) (*trace)["suffix_out"] = out.to(flow_dtype());
  return nn::linear_as(action_out_proj, out.to(flow_dtype())).to(flow_dtype());
}

Pi05TrainOutput Pi05Impl::forward_train(const Pi05Observation& obs, const torch::Tensor& actions, int64_t action_dim,
                                        const FiberTuneHook& hook, at::Generator& generator) {
  check(actions.defined() && actions.dim() == 3, config.name, ": actions must be [B, H, A], got ", shape_of(actions));
  const auto sample = draw_flow_sample(actions.size(0), actions.size(1), actions.size(2), generator);
  return forward_train(obs, actions, action_dim, hook,
                       {sample.noise.to(actions.device()), sample.time.to(actions.device())});
}

Pi05TrainOutput Pi05Impl::forward_train(const Pi05Observation& obs, const torch::Tensor& actions, int64_t action_dim,
                                        const FiberTuneHook& hook, const FlowSample& sample, Pi05Trace* trace) {
  check_observation(obs);
  const int64_t b = obs.images.size(0), h = config.chunk_size, a = config.max_action_dim;
  check(actions.defined() && actions.sizes() == torch::IntArrayRef({b, h, a}), config.name, ": actions must be [", b,
        ", ", h, ", ", a, "] (normalised, zero-padded), got ", shape_of(actions));
  check(action_dim >= 0 && action_dim <= a, config.name, ": action_dim ", action_dim, " outside [0, ", a, "]");
  check(sample.noise.defined() && sample.noise.sizes() == actions.sizes(), config.name, ": noise must be ",
        actions.sizes(), ", got ", shape_of(sample.noise));
  check(sample.time.defined() && sample.time.dim() == 1 && sample.time.size(0) == b, config.name, ": time must be [", b,
        "], got ", shape_of(sample.time));
  const int64_t depth = config.language.depth;
  const int64_t hook_layer = hook.layer < 0 ? config.hook_layer : hook.layer;
  const int64_t cameras = obs.images.size(1), t_img = config.vision.num_patches();
  if (hook.enabled) {
    check(hook_layer < depth, config.name, ": hook layer ", hook_layer, " outside [0, ", depth, ")");
    check(hook.camera >= 0 && hook.camera < cameras, config.name, ": hook camera ", hook.camera, " outside [0, ",
          cameras, ")");
  }

  // Prefix and suffix embeddings. ref: LeRobot PI05Pytorch.embed_prefix / embed_suffix, forward
  auto [prefix, prefix_valid] = embed_prefix(obs);
  const auto f32 = actions.options().dtype(flow_dtype());
  const auto t = sample.time.to(f32).view({b, 1, 1});
  const auto a32 = actions.to(flow_dtype()), eps = sample.noise.to(flow_dtype());
  const auto x_t = t * eps + (1.0 - t) * a32;
  const auto target = eps - a32;
  const auto cond = time_conditioning(sample.time.to(f32));
  auto suffix = nn::linear_as(action_in_proj, x_t);

  const int64_t tp = prefix.size(1);
  const auto bool_opts = prefix_valid.options();
  const auto valid = torch::cat({prefix_valid, torch::ones({b, h}, bool_opts)}, 1);
  auto ar = torch::zeros({b, tp + h}, bool_opts);
  ar.narrow(1, tp, 1).fill_(true);
  const auto mask = additive_mask(attention_pairs(valid, ar));
  const auto positions = valid.to(torch::kLong).cumsum(1) - 1;
  const auto rope = nn::rope_tables(positions, config.language.head_dim, config.language.rope_theta, rope_dtype());
  if (trace != nullptr) {
    (*trace)["prefix_embeds"] = prefix.to(flow_dtype());
    (*trace)["prefix_valid"] = prefix_valid;
    (*trace)["suffix_embeds"] = suffix.to(flow_dtype());
    (*trace)["adarms_cond"] = cond.to(flow_dtype());
    (*trace)["positions"] = positions;
  }

  Pi05TrainOutput out;
  for (int64_t l = 0; l < depth; ++l) {
    if (trace != nullptr) {
      (*trace)["hidden.prefix." + std::to_string(l)] = prefix.to(flow_dtype());
      (*trace)["hidden.suffix." + std::to_string(l)] = suffix.to(flow_dtype());
    }
    if (hook.enabled && l == hook_layer) out.hooked = prefix.narrow(1, hook.camera * t_img, t_img).to(flow_dtype());
    auto* vlm_layer = &language_model().layer(l);
    auto* expert_layer = &expert().layer(l);
    // The action tokens read only the last layer's prefix keys and values, so the prefix stream's
    // own output there is needed only for a trace.
    const bool need_prefix = l + 1 < depth || trace != nullptr;
    const nn::BlockFn block = [=](const std::vector<torch::Tensor>& in) {
      auto r = joint_decoder_layer({{vlm_layer, in[0], {}, need_prefix}, {expert_layer, in[1], in[2], true}},
                                   {rope, mask, {}, {}});
      return need_prefix ? std::vector{r.hidden[0], r.hidden[1]} : std::vector{r.hidden[1]};
    };
    const auto next = gradient_checkpointing
                          ? nn::recompute(block, {prefix, suffix, cond}, params_of({vlm_layer, expert_layer}))
                          : block({prefix, suffix, cond});
    if (need_prefix) prefix = next[0];
    suffix = next.back();
  }
  if (trace != nullptr) (*trace)["hidden.prefix." + std::to_string(depth)] = prefix.to(flow_dtype());

  out.v_t = velocity(suffix, cond, trace);
  const auto per_element = (out.v_t - target).pow(2);  // [B, H, A]
  const int64_t real = action_dim == 0 ? a : action_dim;
  out.task_loss = per_element.narrow(2, 0, real).mean();
  if (trace != nullptr) {
    (*trace)["v_t"] = out.v_t;
    (*trace)["loss"] = out.task_loss;
  }
  return out;
}

Pi05PrefixCache Pi05Impl::encode_prefix(const Pi05Observation& obs) {
  check_observation(obs);
  auto [prefix, valid] = embed_prefix(obs);
  const auto mask = additive_mask(attention_pairs(valid, torch::zeros_like(valid)));
  const auto positions = valid.to(torch::kLong).cumsum(1) - 1;
  const auto rope = nn::rope_tables(positions, config.language.head_dim, config.language.rope_theta, rope_dtype());
  Pi05PrefixCache cache;
  cache.valid = valid;
  const int64_t depth = config.language.depth;
  for (int64_t l = 0; l < depth; ++l) {
    auto r = joint_decoder_layer({{&language_model().layer(l), prefix, {}, l + 1 < depth}}, {rope, mask, {}, {}});
    cache.k.push_back(r.k);
    cache.v.push_back(r.v);
    prefix = r.hidden[0];
  }
  return cache;
}

torch::Tensor Pi05Impl::denoise_step(const Pi05PrefixCache& cache, const torch::Tensor& x_t,
                                     const torch::Tensor& time) {
  const int64_t b = x_t.size(0), h = x_t.size(1), tp = cache.valid.size(1);
  check(x_t.dim() == 3 && h == config.chunk_size && x_t.size(2) == config.max_action_dim, config.name,
        ": x_t must be [B, ", config.chunk_size, ", ", config.max_action_dim, "], got ", x_t.sizes());
  const auto cond = time_conditioning(time.to(flow_dtype()));
  auto suffix = nn::linear_as(action_in_proj, x_t.to(flow_dtype()));
  // Suffix positions continue after the valid prefix tokens; keys are [cached prefix; suffix].
  // ref: LeRobot PI05Pytorch.denoise_step
  const auto offsets = cache.valid.to(torch::kLong).sum(1, /*keepdim=*/true);
  const auto positions = offsets + torch::arange(h, offsets.options()).unsqueeze(0);
  const auto allowed =
      torch::cat({cache.valid.unsqueeze(1).expand({b, h, tp}), torch::ones({b, h, h}, cache.valid.options())}, 2);
  const auto mask = additive_mask(allowed);
  const auto rope = nn::rope_tables(positions, config.expert.head_dim, config.expert.rope_theta, rope_dtype());
  for (int64_t l = 0; l < config.expert.depth; ++l) {
    auto r = joint_decoder_layer({{&expert().layer(l), suffix, cond, true}}, {rope, mask, cache.k[l], cache.v[l]});
    suffix = r.hidden[0];
  }
  return velocity(suffix, cond, nullptr);
}

torch::Tensor Pi05Impl::sample_actions(const Pi05Observation& obs, const torch::Tensor& noise) {
  torch::NoGradGuard no_grad;
  const int64_t b = obs.images.defined() ? obs.images.size(0) : 0;
  check(noise.defined() && noise.sizes() == torch::IntArrayRef({b, config.chunk_size, config.max_action_dim}),
        config.name, ": noise must be [", b, ", ", config.chunk_size, ", ", config.max_action_dim, "], got ",
        shape_of(noise));
  const auto cache = encode_prefix(obs);
  const int64_t steps = config.num_inference_steps;
  const double dt = -1.0 / static_cast<double>(steps);
  auto x = noise.to(flow_dtype());
  for (int64_t i = 0; i < steps; ++i) {
    // t = 1, 1 + dt, ..., computed from the step index so no error accumulates.
    const double t = 1.0 + static_cast<double>(i) * dt;
    const auto time = torch::full({b}, t, x.options());
    x = x + dt * denoise_step(cache, x, time);
  }
  return x;
}

torch::Tensor Pi05Impl::sample_actions(const Pi05Observation& obs, at::Generator& generator) {
  const int64_t b = obs.images.defined() ? obs.images.size(0) : 0;
  const auto noise = torch::randn({b, config.chunk_size, config.max_action_dim}, generator,
                                  torch::TensorOptions().dtype(torch::kFloat));
  return sample_actions(obs, noise.to(obs.images.device()));
}

torch::ScalarType Pi05Impl::flow_dtype() const {
  return action_out_proj->weight.scalar_type() == torch::kDouble ? torch::kDouble : torch::kFloat;
}

void Pi05Impl::set_precision(torch::ScalarType dtype) {
  check(dtype == torch::kFloat || dtype == torch::kBFloat16, config.name,
        ": precision must be float32 or bfloat16, got ", c10::toString(dtype));
  to(dtype);
  if (dtype == torch::kFloat) return;
  // ref: LeRobot PI05Pytorch.to_bfloat16_for_selected_params (the float32 keep-list)
  auto& pg = *paligemma_with_expert->paligemma->model;
  pg.vision_tower->to(torch::kFloat);
  pg.multi_modal_projector->to(torch::kFloat);
  for (auto* stack : {&language_model(), &expert()}) {
    for (int64_t l = 0; l < stack->options.depth; ++l) {
      stack->layer(l).input_layernorm->to(torch::kFloat);
      stack->layer(l).post_attention_layernorm->to(torch::kFloat);
    }
    stack->norm->to(torch::kFloat);
  }
  action_out_proj->to(torch::kFloat);
}

void Pi05Impl::set_frozen(bool freeze_vision_encoder, bool train_expert_only) {
  for (auto& p : parameters()) p.requires_grad_(true);
  auto& pg = *paligemma_with_expert->paligemma;
  if (train_expert_only) {
    for (auto& p : pg.parameters()) p.requires_grad_(false);
  } else if (freeze_vision_encoder) {
    for (auto& p : pg.model->vision_tower->parameters()) p.requires_grad_(false);
  }
}

}  // namespace fibertune
