// Bridge between safetensors files (src/io/safetensors.h) and torch::Tensor.
#pragma once

#include <torch/types.h>

#include <filesystem>
#include <map>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "io/safetensors.h"

namespace fibertune {

// Maps a torch dtype to its safetensors dtype; throws naming `context` if the format lacks it.
safetensors::DType to_dtype(torch::ScalarType type, const std::string& context);
torch::ScalarType to_scalar_type(safetensors::DType dtype);

// The tensor `info` of `file`. With copy = false the result is a zero-copy view of the mapping
// that keeps the mapping alive; the mapping is read-only, so writing to the view crashes. Data
// that is not aligned to its element size (safetensors does not require it) is always copied.
// Copies turn BOOL bytes other than 0 and 1 into true.
torch::Tensor to_tensor(const safetensors::File& file, const safetensors::TensorInfo& info, bool copy = true);

// A copy of the tensor `name`; throws naming the file if it is absent.
torch::Tensor load_tensor(const safetensors::File& file, std::string_view name);

// Copies of every tensor of a checkpoint (anything safetensors::Checkpoint::open accepts).
std::map<std::string, torch::Tensor> load_tensors(const std::filesystem::path& path);

// Writes the tensors (from any device, any strides) in the order given, atomically.
void save_tensors(const std::filesystem::path& path, const std::vector<std::pair<std::string, torch::Tensor>>& tensors,
                  const std::map<std::string, std::string>& metadata = {});

}  // namespace fibertune
