#include "models/gemma.h"

#include <algorithm>
#include <cmath>

#include "core/error.h"
#include "nn/attention.h"

namespace fibertune {
namespace {

torch::nn::Linear no_bias(int64_t in, int64_t out) {
  return torch::nn::Linear(torch::nn::LinearOptions(in, out).bias(false));
}

}  // namespace

GemmaAttentionImpl::GemmaAttentionImpl(const GemmaOptions& options_) : options(options_) {
  check(options.heads % options.kv_heads == 0, "Gemma: ", options.heads, " heads is not a multiple of ",
        options.kv_heads, " kv heads");
  q_proj = register_module("q_proj", no_bias(options.width, options.heads * options.head_dim));
  k_proj = register_module("k_proj", no_bias(options.width, options.kv_heads * options.head_dim));
  v_proj = register_module("v_proj", no_bias(options.width, options.kv_heads * options.head_dim));
  o_proj = register_module("o_proj", no_bias(options.heads * options.head_dim, options.width));
}

GemmaDecoderLayerImpl::GemmaDecoderLayerImpl(const GemmaOptions& options_) : options(options_) {
  const auto norm = nn::GemmaRmsNormOptions(options.width).eps(options.rms_eps).cond_dim(options.adarms_cond_dim);
  self_attn = register_module("self_attn", GemmaAttention(options));
  mlp = register_module("mlp", nn::GatedMlp(nn::GatedMlpOptions(options.width, options.mlp)));
  input_layernorm = register_module("input_layernorm", nn::GemmaRmsNorm(norm));
  post_attention_layernorm = register_module("post_attention_layernorm", nn::GemmaRmsNorm(norm));
}

GemmaModelImpl::GemmaModelImpl(const GemmaOptions& options_) : options(options_) {
  if (options.vocab > 0)
    embed_tokens = register_module("embed_tokens", torch::nn::Embedding(options.vocab, options.width));
  layers = register_module("layers", torch::nn::ModuleList());
  for (int64_t i = 0; i < options.depth; ++i) layers->push_back(GemmaDecoderLayer(options));
  norm = register_module(
      "norm",
      nn::GemmaRmsNorm(nn::GemmaRmsNormOptions(options.width).eps(options.rms_eps).cond_dim(options.adarms_cond_dim)));
}

torch::Tensor GemmaModelImpl::embed(const torch::Tensor& tokens) {
  check(!embed_tokens.is_empty(), "Gemma: this stack has no token embedding");
  check(tokens.dim() == 2, "Gemma: tokens must be [B, L], got ", tokens.sizes());
  if (tokens.numel() > 0 && tokens.is_cpu()) {
    // Scanned where they lie (a few hundred ids), without tensor ops.
    const auto ids = tokens.to(torch::kLong).contiguous();
    const auto [lo, hi] = std::minmax_element(ids.data_ptr<int64_t>(), ids.data_ptr<int64_t>() + ids.numel());
    check(*lo >= 0 && *hi < options.vocab, "Gemma: token ids must lie in [0, ", options.vocab, "), got [", *lo, ", ",
          *hi, "]");
  } else if (tokens.numel() > 0) {
    // On a GPU the range is asserted on the device, so the forward pass never waits for it.
    torch::_assert_async(tokens.ge(0).logical_and(tokens.lt(options.vocab)).all());
  }
  // ref: openpi gemma.py Embedder.encode; HF GemmaModel (normalizer in the hidden dtype)
  const auto e = embed_tokens(tokens);
  return e * std::sqrt(static_cast<double>(options.width));
}

GemmaDecoderLayerImpl& GemmaModelImpl::layer(int64_t i) { return *layers->ptr<GemmaDecoderLayerImpl>(i); }

LayerResult joint_decoder_layer(const std::vector<LayerStream>& streams, const LayerAttention& attention) {
  check(!streams.empty(), "joint_decoder_layer: no streams");
  const auto& o0 = streams[0].layer->options;
  const int64_t heads = o0.heads, kv_heads = o0.kv_heads, dh = o0.head_dim;
  for (const auto& s : streams) {
    check(s.layer->options.heads == heads && s.layer->options.kv_heads == kv_heads && s.layer->options.head_dim == dh,
          "joint_decoder_layer: experts disagree in heads / kv heads / head_dim; shared attention needs them equal");
  }
  const int64_t b = streams[0].hidden.size(0);

  // Per stream: pre-attention norm and projections, RoPE with that stream's slice of positions.
  std::vector<torch::Tensor> qs, ks, vs, gates;
  std::vector<int64_t> offsets;  // each stream's first new-token index
  int64_t offset = 0;
  for (const auto& s : streams) {
    auto& attn = *s.layer->self_attn;
    const int64_t t = s.hidden.size(1);
    const auto normed = s.layer->input_layernorm(s.hidden, s.cond);
    const auto y = normed.y.to(attn.q_proj->weight.scalar_type());
    const nn::RopeTables rope{attention.rope.cos.narrow(2, offset, t), attention.rope.sin.narrow(2, offset, t)};
    ks.push_back(nn::apply_rope(attn.k_proj(y).view({b, t, kv_heads, dh}).transpose(1, 2), rope));
    vs.push_back(attn.v_proj(y).view({b, t, kv_heads, dh}).transpose(1, 2));
    qs.push_back(s.need_output ? nn::apply_rope(attn.q_proj(y).view({b, t, heads, dh}).transpose(1, 2), rope)
                               : torch::Tensor());
    gates.push_back(normed.gate);
    offsets.push_back(offset);
    offset += t;
  }
  LayerResult result;
  result.k = ks.size() == 1 ? ks[0] : torch::cat(ks, 2);
  result.v = vs.size() == 1 ? vs[0] : torch::cat(vs, 2);
  result.hidden.resize(streams.size());

  // Queries of the streams that need an output, with their mask rows.
  std::vector<torch::Tensor> q_parts, mask_rows;
  for (size_t i = 0; i < streams.size(); ++i) {
    if (!streams[i].need_output) continue;
    q_parts.push_back(qs[i]);
    mask_rows.push_back(attention.mask.narrow(2, offsets[i], streams[i].hidden.size(1)));
  }
  if (q_parts.empty()) return result;
  auto key = result.k, value = result.v;
  if (attention.past_k.defined()) {
    key = torch::cat({attention.past_k.to(key.scalar_type()), key}, 2);
    value = torch::cat({attention.past_v.to(value.scalar_type()), value}, 2);
  }
  check(attention.mask.size(-1) == key.size(2), "joint_decoder_layer: mask covers ", attention.mask.size(-1),
        " keys, the layer has ", key.size(2));
  const auto dtype = key.scalar_type();
  std::vector<torch::Tensor> q_cast;
  for (auto& q : q_parts) q_cast.push_back(q.to(dtype));
  const auto q = q_cast.size() == 1 ? q_cast[0] : torch::cat(q_cast, 2);
  const auto mask = mask_rows.size() == 1 ? mask_rows[0] : torch::cat(mask_rows, 2);
  // q is scaled by head_dim^-0.5, the attention default. ref: pi05_lerobot.md 1.2
  const auto out = nn::attention(q, key, value, mask).transpose(1, 2).reshape({b, q.size(2), heads * dh});

  int64_t row = 0;
  for (size_t i = 0; i < streams.size(); ++i) {
    const auto& s = streams[i];
    if (!s.need_output) continue;
    auto& layer = *s.layer;
    const int64_t t = s.hidden.size(1);
    const auto attn_out = nn::linear_as(layer.self_attn->o_proj, out.narrow(1, row, t)).to(s.hidden.scalar_type());
    row += t;
    auto h = nn::gated_residual(s.hidden, attn_out, gates[i]);
    const auto normed = layer.post_attention_layernorm(h, s.cond);
    h = nn::gated_residual(h, layer.mlp(normed.y).to(h.scalar_type()), normed.gate);
    result.hidden[i] = h;
  }
  return result;
}

torch::Tensor additive_mask(const torch::Tensor& allowed) {
  const auto zero = torch::zeros({}, torch::TensorOptions().dtype(torch::kFloat).device(allowed.device()));
  return torch::where(allowed, zero, torch::full({}, kMaskValue, zero.options())).unsqueeze(1);
}

torch::Tensor attention_pairs(const torch::Tensor& valid, const torch::Tensor& ar) {
  check(valid.dim() == 2 && valid.sizes() == ar.sizes(), "attention_pairs: valid ", valid.sizes(), " and ar ",
        ar.sizes(), " must both be [B, T]");
  const auto cum = ar.to(torch::kLong).cumsum(1);
  const auto causal = cum.unsqueeze(1) <= cum.unsqueeze(2);  // [B, i, j]: cum[j] <= cum[i]
  const auto pad = valid.unsqueeze(1) & valid.unsqueeze(2);
  return causal & pad;
}

}  // namespace fibertune
