// The shapes of pi0.5's parts: the SigLIP vision tower (models/siglip.h) and the Gemma stacks
// (models/gemma.h). Torch-free, so that named configs (models/configs.h) and their config.json
// parse without LibTorch.
#pragma once

#include <cstdint>

namespace fibertune {

struct SiglipOptions {
  int64_t image_size = 224;
  int64_t patch_size = 14;
  int64_t width = 1152;
  int64_t depth = 27;
  int64_t heads = 16;
  int64_t mlp = 4304;
  double layer_norm_eps = 1e-6;

  int64_t grid() const { return image_size / patch_size; }
  int64_t num_patches() const { return grid() * grid(); }
};

struct GemmaOptions {
  int64_t width = 2048;
  int64_t depth = 18;
  int64_t heads = 8;
  int64_t kv_heads = 1;
  int64_t head_dim = 256;
  int64_t mlp = 16384;
  int64_t vocab = 257152;  // 0: no token embedding (the action expert)
  double rms_eps = 1e-6;
  double rope_theta = 10000.0;
  int64_t adarms_cond_dim = 0;  // > 0: every norm is an adaRMSNorm conditioned on [B, this]
};

}  // namespace fibertune
