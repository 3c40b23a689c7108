// Shared by the pi0.5 tests: the reference dump (tests/fixtures/models/pi05_tiny_parity.safetensors,
// written by make_pi05_parity.py there) and a tiny model loaded with its weights.
#pragma once

#include <torch/torch.h>

#include <map>
#include <string>

#include "models/configs.h"
#include "models/pi05.h"
#include "models/pi05_weights.h"
#include "nn/tensor_file.h"

namespace fibertune::testing {

struct Pi05Reference {
  std::map<std::string, torch::Tensor> t;
  const torch::Tensor& operator[](const std::string& name) const { return t.at(name); }

  std::map<std::string, torch::Tensor> weights() const {
    std::map<std::string, torch::Tensor> w;
    for (const auto& [name, tensor] : t) {
      if (name.starts_with("w.")) w[name.substr(2)] = tensor;
    }
    return w;
  }
  Pi05Observation observation() const {
    return {t.at("in.images"), t.at("in.image_masks").to(torch::kBool), t.at("in.tokens"),
            t.at("in.token_masks").to(torch::kBool)};
  }
};

inline const Pi05Reference& pi05_reference() {
  static const Pi05Reference r{
      load_tensors(std::string(FIBERTUNE_TEST_DATA_DIR) + "/models/pi05_tiny_parity.safetensors")};
  return r;
}

inline Pi05 reference_pi05() {
  Pi05 model(pi05_config("pi05-tiny"));
  load_pi05_weights(*model, pi05_reference().weights());
  return model;
}

// max |a - b| / max |b|: relative error at the scale of the reference tensor.
inline double relative_error(const torch::Tensor& a, const torch::Tensor& b) {
  const auto b64 = b.to(torch::kDouble);
  const auto a64 = a.to(torch::kDouble).reshape(b.sizes());
  const double scale = std::max(b64.abs().max().item<double>(), 1e-300);
  return (a64 - b64).abs().max().item<double>() / scale;
}

}  // namespace fibertune::testing
