// A safetensors dump of named inputs (the objective/diagnostics CLI contracts): every lookup
// checks presence, rank, shape, dtype and finiteness and fails with one line naming the file
// and the tensor.
#pragma once

#include <torch/torch.h>

#include <filesystem>
#include <map>
#include <string>
#include <vector>

namespace fibertune::cli {

class TensorDump {
 public:
  explicit TensorDump(const std::filesystem::path& path);

  // The tensor `name` with `dims.size()` dimensions. dims[i] >= 0 must match exactly; a
  // negative entry is free. `labels` names the axes for the message, e.g. "[B, T, d]".
  // Only float32/float64 are accepted, non-finite values are rejected.
  torch::Tensor get(const std::string& name, const std::vector<int64_t>& dims, const std::string& labels) const;
  // The same for an integer or boolean tensor (U8, BOOL, I32 or I64), returned as stored.
  torch::Tensor get_integer(const std::string& name, const std::vector<int64_t>& dims, const std::string& labels) const;

  bool has(const std::string& name) const { return tensors_.count(name) != 0; }
  double metadata_number(const std::string& key, double fallback) const;
  const std::filesystem::path& path() const { return path_; }

 private:
  // The tensor `name` after the presence and shape checks of get().
  const torch::Tensor& shaped(const std::string& name, const std::vector<int64_t>& dims,
                              const std::string& labels) const;

  std::filesystem::path path_;
  std::map<std::string, torch::Tensor> tensors_;
  std::map<std::string, std::string> metadata_;
};

}  // namespace fibertune::cli
