// Loading the objective reference vectors (tests/fixtures/objective/*.safetensors, float64 ground
// truth from a literal transcription of the paper's formulas; see README.md there).
#pragma once

#include <torch/torch.h>

#include <map>
#include <string>

#include "io/safetensors.h"
#include "nn/tensor_file.h"
#include "objective/adapter.h"

namespace fibertune::testing {

inline std::string reference_path(const std::string& name) {
  return std::string(FIBERTUNE_TEST_DATA_DIR) + "/objective/" + name + ".safetensors";
}

struct Reference {
  std::map<std::string, torch::Tensor> t;
  double eta = 1e-4;
  const torch::Tensor& operator[](const std::string& name) const { return t.at(name); }
};

inline Reference load_reference(const std::string& name) {
  Reference r;
  const auto path = reference_path(name);
  r.t = load_tensors(path);
  const auto meta = safetensors::File::open(path).metadata();
  if (auto it = meta.find("eta"); it != meta.end()) r.eta = std::stod(it->second);
  return r;
}

// The reference's adapter g, in `dtype`.
inline FixedAdapter reference_adapter(const Reference& r, torch::ScalarType dtype) {
  const auto& w1 = r["in.adapter.fc1.w"];
  FixedAdapter g(FixedAdapterOptions(w1.size(1), r["in.adapter.fc3.w"].size(0)).hidden(w1.size(0)));
  g->to(dtype);
  torch::NoGradGuard no_grad;
  g->ln->weight.copy_(r["in.adapter.ln.w"]);
  g->ln->bias.copy_(r["in.adapter.ln.b"]);
  g->fc1->weight.copy_(w1);
  g->fc1->bias.copy_(r["in.adapter.fc1.b"]);
  g->fc2->weight.copy_(r["in.adapter.fc2.w"]);
  g->fc2->bias.copy_(r["in.adapter.fc2.b"]);
  g->fc3->weight.copy_(r["in.adapter.fc3.w"]);
  g->fc3->bias.copy_(r["in.adapter.fc3.b"]);
  return g;
}

// max |a - b| / max |b|: relative error at the scale of the reference tensor.
inline double relative_error(const torch::Tensor& a, const torch::Tensor& b) {
  const auto a64 = a.to(torch::kDouble).reshape(b.sizes());
  const double scale = std::max(b.abs().max().item<double>(), 1e-300);
  return (a64 - b).abs().max().item<double>() / scale;
}

}  // namespace fibertune::testing
