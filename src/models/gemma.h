// Gemma decoder stacks as pi0.5 uses them: the PaliGemma language model (Gemma 2B) and the
// action expert (Gemma 300M with adaRMSNorm), advancing layer by layer with one shared
// attention over both streams ("mixture of two experts").
// ref: HF transformers models/gemma/modeling_gemma.py; openpi src/openpi/models/gemma.py;
//      LeRobot policies/pi05/modeling_pi05.py (compute_layer_complete); pi05_lerobot.md 1.2-1.7
//
// Per layer and stream: RMSNorm (1 + w) or adaRMSNorm -> q, k, v (no biases, MQA) ->
// [joint over streams: concatenate along the sequence, RoPE on the joint positions, one
// attention with the joint additive mask] -> split -> o_proj -> (gated) residual ->
// pre-FFN norm -> GELU-tanh gated MLP -> (gated) residual.
// Parameter names follow the checkpoint: embed_tokens, layers.{i}.self_attn.{q,k,v,o}_proj,
// layers.{i}.mlp.{gate,up,down}_proj, layers.{i}.{input,post_attention}_layernorm.{weight |
// dense.{weight,bias}}, norm.
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <vector>

#include "models/part_options.h"
#include "nn/mlp.h"
#include "nn/rms_norm.h"
#include "nn/rope.h"

namespace fibertune {

// The additive mask value Gemma and openpi use: finite, so a row with every key masked gets
// uniform attention instead of NaN. ref: openpi pi0.py / gemma.py (-2.3819763e38)
constexpr float kMaskValue = -2.3819763e38F;

class GemmaAttentionImpl : public torch::nn::Module {
 public:
  explicit GemmaAttentionImpl(const GemmaOptions& options);

  GemmaOptions options;
  torch::nn::Linear q_proj{nullptr}, k_proj{nullptr}, v_proj{nullptr}, o_proj{nullptr};
};
TORCH_MODULE(GemmaAttention);

class GemmaDecoderLayerImpl : public torch::nn::Module {
 public:
  explicit GemmaDecoderLayerImpl(const GemmaOptions& options);

  GemmaOptions options;
  GemmaAttention self_attn{nullptr};
  nn::GatedMlp mlp{nullptr};
  nn::GemmaRmsNorm input_layernorm{nullptr}, post_attention_layernorm{nullptr};
};
TORCH_MODULE(GemmaDecoderLayer);

class GemmaModelImpl : public torch::nn::Module {
 public:
  explicit GemmaModelImpl(const GemmaOptions& options);

  // Token embedding scaled by sqrt(width) in the embedding's dtype, as Gemma does.
  // tokens [B, L] int64 -> [B, L, width]. Throws fibertune::Error without an embedding or on
  // out-of-range ids.
  torch::Tensor embed(const torch::Tensor& tokens);
  GemmaDecoderLayerImpl& layer(int64_t i);

  GemmaOptions options;
  torch::nn::Embedding embed_tokens{nullptr};  // absent when options.vocab == 0
  torch::nn::ModuleList layers{nullptr};
  nn::GemmaRmsNorm norm{nullptr};
};
TORCH_MODULE(GemmaModel);

// One stream entering a joint layer.
struct LayerStream {
  GemmaDecoderLayerImpl* layer = nullptr;
  torch::Tensor hidden;     // [B, T_s, width_s]
  torch::Tensor cond;       // [B, cond_dim] for adaRMS layers, else undefined
  bool need_output = true;  // false: only this stream's keys/values matter (skips its query, o_proj, MLP)
};

// What the streams attend with. Positions cover the new tokens of all streams, concatenated.
struct LayerAttention {
  nn::RopeTables rope;   // for [B, sum T_s] positions
  torch::Tensor mask;    // additive float [B, 1, sum T_s, T_past + sum T_s]
  torch::Tensor past_k;  // optional cached post-RoPE keys   [B, Hkv, T_past, Dh]
  torch::Tensor past_v;  // optional cached values           [B, Hkv, T_past, Dh]
};

struct LayerResult {
  std::vector<torch::Tensor> hidden;  // per stream; undefined where need_output was false
  torch::Tensor k, v;                 // post-RoPE keys and values of the new tokens [B, Hkv, sum T_s, Dh]
};

// Runs one decoder layer over the streams with shared attention (pi05_lerobot.md 1.6). The
// layers must agree in heads, kv_heads and head_dim. Throws fibertune::Error on mismatches.
LayerResult joint_decoder_layer(const std::vector<LayerStream>& streams, const LayerAttention& attention);

// The additive mask [B, 1, Tq, Tk] from the allowed pairs [B, Tq, Tk] (bool).
torch::Tensor additive_mask(const torch::Tensor& allowed);

// Big-vision's make_attn_mask: token i attends to j iff cumsum(ar)[j] <= cumsum(ar)[i] and both
// are valid. valid, ar [B, T] bool -> allowed [B, T, T] bool. ref: openpi pi0.py make_attn_mask
torch::Tensor attention_pairs(const torch::Tensor& valid, const torch::Tensor& ar);

}  // namespace fibertune
