#include "models/radio.h"

#include <algorithm>
#include <cmath>
#include <set>
#include <sstream>

#include "core/error.h"
#include "core/shape_text.h"
#include "io/safetensors.h"
#include "nn/attention.h"
#include "nn/tensor_file.h"

namespace fibertune {
namespace {

namespace F = torch::nn::functional;

void check_options(const RadioOptions& o) {
  check(o.patch_size > 0 && o.width > 0 && o.depth > 0 && o.heads > 0 && o.mlp_dim > 0 && o.pos_grid > 0 &&
            o.num_cls_tokens >= 0 && o.num_registers >= 0,
        "radio options: sizes must be positive (patch ", o.patch_size, ", width ", o.width, ", depth ", o.depth,
        ", heads ", o.heads, ", mlp ", o.mlp_dim, ", grid ", o.pos_grid, ")");
  check(o.width % o.heads == 0, "radio options: width ", o.width, " is not a multiple of heads ", o.heads);
}

}  // namespace

RadioOptions radio_options(std::string_view name) {
  RadioOptions o;
  if (name == "radio-l") return o;  // ref: radio/common.py "c-radio_v3-l", extra_timm_models.py
  if (name == "radio-tiny") {
    o.patch_size = 8;
    o.width = 32;
    o.depth = 2;
    o.heads = 4;
    o.mlp_dim = 64;
    o.pos_grid = 8;
    o.num_cls_tokens = 2;
    o.num_registers = 2;
    return o;
  }
  fail("unknown RADIO variant '", name, "' (known: radio-l, radio-tiny)");
}

// --- modules ---------------------------------------------------------------------------------

RadioClsTokenImpl::RadioClsTokenImpl(int64_t count, int64_t width) {
  // ref: radio/cls_token.py, randn * ndim^-0.5
  token = register_parameter("token", torch::randn({count, width}) / std::sqrt(double(width)));
}

torch::Tensor RadioClsTokenImpl::forward(const torch::Tensor& x) {
  if (token.size(0) == 0) return x;
  return torch::cat({token.unsqueeze(0).expand({x.size(0), -1, -1}).to(x.scalar_type()), x}, 1);
}

RadioPatchGeneratorImpl::RadioPatchGeneratorImpl(const RadioOptions& o) : options(o) {
  const int64_t p = o.patch_size;
  embedder = register_module("embedder", torch::nn::Linear(torch::nn::LinearOptions(3 * p * p, o.width).bias(false)));
  pos_embed =
      register_parameter("pos_embed", torch::randn({1, o.pos_grid * o.pos_grid, o.width}) / std::sqrt(double(o.width)));
  cls_token = register_module("cls_token", RadioClsToken(o.num_prefix_tokens(), o.width));
}

torch::Tensor RadioPatchGeneratorImpl::position_embedding(int64_t rows, int64_t cols) const {
  const int64_t g = options.pos_grid;
  if (rows == g && cols == g) return pos_embed;
  // ref: radio/vit_patch_generator.py ViTPatchGenerator._get_pos_embeddings, eval-mode CPE
  // branch: resize the stored grid bilinearly (align_corners=False, no antialias, in float32)
  // to a square of max(rows, cols) patches, then keep its top-left rows x cols window
  // (`window_select`). The resize is square so a non-square input sees an undistorted crop.
  auto grid = pos_embed.reshape({1, g, g, options.width}).permute({0, 3, 1, 2});  // [1, D, G, G]
  const int64_t side = std::max(rows, cols);
  grid = F::interpolate(grid.to(torch::kFloat), F::InterpolateFuncOptions()
                                                    .size(std::vector<int64_t>{side, side})
                                                    .mode(torch::kBilinear)
                                                    .align_corners(false))
             .to(pos_embed.scalar_type());
  grid = grid.slice(2, 0, rows).slice(3, 0, cols);  // [1, D, rows, cols]
  return grid.flatten(2).permute({0, 2, 1});        // [1, rows * cols, D]
}

torch::Tensor RadioPatchGeneratorImpl::forward(const torch::Tensor& x, RadioTrace* trace) {
  const int64_t p = options.patch_size;
  const int64_t b = x.size(0), rows = x.size(2) / p, cols = x.size(3) / p;
  // ref: radio/vit_patch_generator.py Im2Patches, 'b c (py yy) (px xx) -> b (py px) (c yy xx)'
  auto patches = x.reshape({b, 3, rows, p, cols, p}).permute({0, 2, 4, 1, 3, 5}).reshape({b, rows * cols, 3 * p * p});
  auto tokens = embedder(patches);  // [B, N, D]
  const auto pos = position_embedding(rows, cols);
  if (trace) {
    (*trace)["patch_embed"] = tokens;
    (*trace)["pos_embed"] = pos;
  }
  tokens = tokens + pos;
  return cls_token(tokens);  // [B, P + N, D]; patch_normalizer is Identity for C-RADIOv3
}

RadioLayerScaleImpl::RadioLayerScaleImpl(int64_t width) {
  grandma = register_parameter("grandma", torch::full({width}, 1e-5));  // init_values = 1e-5
}

RadioAttentionImpl::RadioAttentionImpl(int64_t width, int64_t heads_) : heads(heads_) {
  qkv = register_module("qkv", torch::nn::Linear(torch::nn::LinearOptions(width, 3 * width)));
  proj = register_module("proj", torch::nn::Linear(torch::nn::LinearOptions(width, width)));
}

torch::Tensor RadioAttentionImpl::forward(const torch::Tensor& x) {
  const int64_t b = x.size(0), t = x.size(1), d = x.size(2);
  // ref: timm vision_transformer.py Attention: reshape(B, N, 3, H, Dh).permute(2, 0, 3, 1, 4)
  const auto qkv_heads = qkv(x).reshape({b, t, 3, heads, d / heads}).permute({2, 0, 3, 1, 4});
  const auto out = nn::attention(qkv_heads[0], qkv_heads[1], qkv_heads[2]);  // [B, H, T, Dh]
  return proj(out.transpose(1, 2).reshape({b, t, d}));
}

RadioMlpImpl::RadioMlpImpl(int64_t width, int64_t hidden) {
  fc1 = register_module("fc1", torch::nn::Linear(width, hidden));
  fc2 = register_module("fc2", torch::nn::Linear(hidden, width));
}

torch::Tensor RadioMlpImpl::forward(const torch::Tensor& x) {
  // Exact GELU, x Phi(x), written out: LibTorch 1.13's CPU gelu goes through oneDNN, which asks
  // the CPU allocator for raw (deleter-less) memory, and the caching allocator of
  // nn/cpu_allocator.h does not serve raw requests. The erf form is the same function.
  auto h = fc1(x);
  h = h * 0.5 * (1.0 + torch::erf(h * M_SQRT1_2));
  return fc2(h);
}

RadioBlockImpl::RadioBlockImpl(const RadioOptions& o) {
  const auto norm_options = torch::nn::LayerNormOptions({o.width}).eps(o.norm_eps);
  norm1 = register_module("norm1", torch::nn::LayerNorm(norm_options));
  attn = register_module("attn", RadioAttention(o.width, o.heads));
  ls1 = register_module("ls1", RadioLayerScale(o.width));
  norm2 = register_module("norm2", torch::nn::LayerNorm(norm_options));
  mlp = register_module("mlp", RadioMlp(o.width, o.mlp_dim));
  ls2 = register_module("ls2", RadioLayerScale(o.width));
}

torch::Tensor RadioBlockImpl::forward(const torch::Tensor& x) {
  // ref: timm vision_transformer.py Block.forward (drop_path is Identity at eval)
  auto y = x + ls1(attn(norm1(x)));
  return y + ls2(mlp(norm2(y)));
}

RadioVitImpl::RadioVitImpl(const RadioOptions& o) : options(o) {
  patch_generator = register_module("patch_generator", RadioPatchGenerator(o));
  blocks = register_module("blocks", torch::nn::ModuleList());
  for (int64_t i = 0; i < o.depth; ++i) blocks->push_back(RadioBlock(o));
  if (o.final_norm)
    norm = register_module("norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({o.width}).eps(o.norm_eps)));
}

torch::Tensor RadioVitImpl::forward(const torch::Tensor& x, RadioTrace* trace) {
  // ref: radio/enable_cpe_support.py _forward_cpe
  auto y = patch_generator(x, trace);
  if (trace) (*trace)["tokens"] = y;
  for (size_t i = 0; i < blocks->size(); ++i) {
    y = blocks[i]->as<RadioBlock>()->forward(y);
    if (trace) (*trace)["block." + std::to_string(i)] = y;
  }
  if (!norm.is_empty()) y = norm(y);
  return y;
}

RadioImpl::RadioImpl(RadioOptions options) : options_(std::move(options)) {
  check_options(options_);
  model = register_module("model", RadioVit(options_));
  input_conditioner = register_module("input_conditioner", std::make_shared<torch::nn::Module>());
  const auto as_column = [](const std::array<double, 3>& v) {
    return torch::tensor({v[0], v[1], v[2]}, torch::kFloat).view({3, 1, 1});
  };
  norm_mean_ = input_conditioner->register_buffer("norm_mean", as_column(options_.mean));
  norm_std_ = input_conditioner->register_buffer("norm_std", as_column(options_.std));
  if (options_.feature_normalizer) {
    feature_normalizer = register_module("feature_normalizer", std::make_shared<torch::nn::Module>());
    feature_mean_ = feature_normalizer->register_buffer("mean", torch::zeros({options_.width}));
    feature_tx_ = feature_normalizer->register_buffer("tx", torch::eye(options_.width));
  }
  // A teacher is frozen.
  for (auto& p : parameters()) p.set_requires_grad(false);
  eval();
}

int64_t RadioImpl::num_tokens(int64_t height, int64_t width) const {
  return (height / options_.patch_size) * (width / options_.patch_size);
}

torch::Tensor RadioImpl::encode(const torch::Tensor& images, RadioTrace* trace) {
  torch::NoGradGuard no_grad;
  return features(images, trace);
}

torch::Tensor RadioImpl::features(const torch::Tensor& images, RadioTrace* trace) {
  const int64_t p = options_.patch_size;
  check(images.defined() && images.dim() == 4 && images.size(1) == 3, "radio encode: images must be [B, 3, H, W], got ",
        images.defined() ? images.sizes() : torch::IntArrayRef{});
  check(images.is_floating_point(), "radio encode: images must be float in [0, 1], got ", images.scalar_type());
  // ref: radio/radio_model.py RADIOModel.forward: the resolution must be a multiple of the patch.
  check(images.size(2) % p == 0 && images.size(3) % p == 0 && images.size(2) > 0 && images.size(3) > 0,
        "radio encode: H and W must be positive multiples of the patch size ", p, ", got ", images.size(2), " x ",
        images.size(3));
  const auto dtype = model->patch_generator->pos_embed.scalar_type();
  const auto device = model->patch_generator->pos_embed.device();
  // ref: radio/input_conditioner.py InputConditioner.forward, then cast to the model dtype.
  const auto x =
      ((images.to(device, torch::kFloat) - norm_mean_.to(device, torch::kFloat)) / norm_std_.to(device, torch::kFloat))
          .to(dtype);
  if (trace) (*trace)["conditioned"] = x;
  const auto y = model(x, trace);
  // ref: radio/radio_model.py _extract_final: features = y[:, num_skip:]
  auto features = y.slice(1, options_.num_prefix_tokens());
  if (feature_normalizer) {
    // ref: radio/feature_normalizer.py _run_kernel: (x - mean) @ tx.T
    features = torch::matmul(features - feature_mean_, feature_tx_.t());
  }
  if (trace) (*trace)["features"] = features;
  return features;
}

// --- loading ---------------------------------------------------------------------------------

namespace {

struct LayoutNames {
  std::string root;  // prefix every name of this layout has ("" for the hub layout)
  std::vector<std::pair<std::string, std::string>> renames;  // checkpoint prefix -> module prefix
  std::vector<std::string> ignored;                          // prefixes (or exact names) RADIO has and encode() ignores
};

LayoutNames layout_names(RadioLayout layout) {
  if (layout == RadioLayout::kHuggingFace) {
    // ref: radio/hf_model.py: RADIOModel (HF) holds `radio_model` = radio_model.RADIOModel.
    return {"radio_model.",
            {{"radio_model.model.", "model."},
             {"radio_model.input_conditioner.", "input_conditioner."},
             {"radio_model.feature_normalizer.", "feature_normalizer."}},
            {"radio_model.summary_idxs", "radio_model.model.reg_token", "radio_model.adaptors.",
             "radio_model.inter_feature_normalizer."}};
  }
  // ref: hubconf.py: backbone under `base_model.`, adaptors under `_heads.` / `_feature_projections.`.
  return {"",
          {{"base_model.", "model."},
           {"input_conditioner.", "input_conditioner."},
           {"_feature_normalizer.", "feature_normalizer."}},
          {"summary_idxs", "base_model.reg_token", "_heads.", "_feature_projections.",
           "_intermediate_feature_normalizer."}};
}

bool matches(std::string_view name, const std::string& pattern) {
  return pattern.ends_with(".") ? name.starts_with(pattern) : name == pattern;
}

std::string join(const std::vector<std::string>& names) {
  std::string out;
  for (const auto& n : names) out += (out.empty() ? "" : ", ") + n;
  return out;
}

}  // namespace

RadioLayout detect_radio_layout(const safetensors::Checkpoint& checkpoint) {
  bool hf = false, hub = false;
  for (const auto& name : checkpoint.names()) {
    hf = hf || name.starts_with("radio_model.model.");
    hub = hub || name.starts_with("base_model.");
  }
  check(hf != hub, checkpoint.path().string(),
        hf ? ": mixes RADIO layouts (names under both radio_model.model. and base_model.)"
           : ": no RADIO tensors (expected names under radio_model.model. or base_model.)");
  return hf ? RadioLayout::kHuggingFace : RadioLayout::kTorchHub;
}

RadioLoadReport load_radio_weights(Radio& radio, const safetensors::Checkpoint& checkpoint) {
  RadioLoadReport report;
  report.layout = detect_radio_layout(checkpoint);
  const auto names = layout_names(report.layout);
  const auto label = checkpoint.path().string();

  std::map<std::string, torch::Tensor> targets;
  for (const auto& item : radio->named_parameters(true)) targets[item.key()] = item.value();
  for (const auto& item : radio->named_buffers(true)) targets[item.key()] = item.value();

  std::vector<std::string> unexpected, misshaped, bad_dtype;
  std::set<std::string> loaded;
  torch::NoGradGuard no_grad;
  for (const auto& name : checkpoint.names()) {
    if (std::any_of(names.ignored.begin(), names.ignored.end(),
                    [&](const std::string& p) { return matches(name, p); })) {
      report.ignored.push_back(name);
      continue;
    }
    std::string target;
    for (const auto& [from, to] : names.renames) {
      if (name.starts_with(from)) {
        target = to + name.substr(from.size());
        break;
      }
    }
    // ref: radio/dinov2_arch.py LayerScale._load_from_state_dict accepts `gamma` for `grandma`.
    if (target.ends_with(".gamma") && target.find(".ls") != std::string::npos)
      target = target.substr(0, target.size() - 5) + "grandma";
    const auto it = target.empty() ? targets.end() : targets.find(target);
    if (it == targets.end()) {
      unexpected.push_back(name);
      continue;
    }
    if (!loaded.insert(target).second) {
      unexpected.push_back(name + " (a second copy of " + target + ")");
      continue;
    }
    const auto ref = checkpoint.at(name);
    const auto& info = *ref.info;
    auto& param = it->second;
    if (info.shape != param.sizes().vec()) {
      misshaped.push_back(name + " " + shape_text(info.shape) + " (expected " + shape_text(param.sizes().vec()) + ")");
      continue;
    }
    using safetensors::DType;
    if (info.dtype != DType::kF32 && info.dtype != DType::kF16 && info.dtype != DType::kBF16 &&
        info.dtype != DType::kF64) {
      bad_dtype.push_back(name + " " + std::string(safetensors::dtype_name(info.dtype)));
      continue;
    }
    param.copy_(to_tensor(*ref.file, info, /*copy=*/false));
    ++report.loaded;
  }
  std::vector<std::string> missing;
  for (const auto& [target, tensor] : targets) {
    // The conditioner's buffers hold RADIO's default OpenAI-CLIP statistics; a checkpoint
    // that leaves them out means those.
    if (!loaded.count(target) && !target.starts_with("input_conditioner.")) missing.push_back(target);
  }
  if (missing.empty() && unexpected.empty() && misshaped.empty() && bad_dtype.empty()) return report;
  std::string message = label + ": does not match the RADIO model (width " + std::to_string(radio->options().width) +
                        ", depth " + std::to_string(radio->options().depth) + ")";
  if (!missing.empty()) message += "; missing: " + join(missing);
  if (!unexpected.empty()) message += "; unexpected: " + join(unexpected);
  if (!misshaped.empty()) message += "; wrong shape: " + join(misshaped);
  if (!bad_dtype.empty()) message += "; not a float dtype: " + join(bad_dtype);
  fail(message);
}

Radio load_radio(const std::filesystem::path& path, RadioOptions options, RadioLoadReport* report) {
  const auto checkpoint = safetensors::Checkpoint::open(path);
  const auto layout = detect_radio_layout(checkpoint);
  const bool hf = layout == RadioLayout::kHuggingFace;
  if (checkpoint.find(hf ? "radio_model.model.norm.weight" : "base_model.norm.weight")) options.final_norm = true;
  if (checkpoint.find(hf ? "radio_model.feature_normalizer.mean" : "_feature_normalizer.mean"))
    options.feature_normalizer = true;
  Radio radio(options);
  auto r = load_radio_weights(radio, checkpoint);
  if (report) *report = std::move(r);
  return radio;
}

}  // namespace fibertune
