#include "nn/tensor_file.h"

#include <torch/torch.h>

#include <cstdint>
#include <cstring>

#include "core/error.h"

namespace fibertune {
namespace {

using safetensors::DType;

bool is_aligned(const void* data, size_t alignment) { return reinterpret_cast<uintptr_t>(data) % alignment == 0; }

torch::Tensor copy_out(std::span<const std::byte> bytes, const safetensors::TensorInfo& info) {
  // Torch assumes bool bytes are 0 or 1, so BOOL goes through uint8 and != 0.
  const bool is_bool = info.dtype == DType::kBool;
  auto tensor = torch::empty(info.shape, is_bool ? torch::kByte : to_scalar_type(info.dtype));
  std::memcpy(tensor.data_ptr(), bytes.data(), bytes.size());
  return is_bool ? tensor.ne(0) : tensor;
}

}  // namespace

safetensors::DType to_dtype(torch::ScalarType type, const std::string& context) {
  switch (type) {
    case torch::kDouble: return DType::kF64;
    case torch::kFloat: return DType::kF32;
    case torch::kHalf: return DType::kF16;
    case torch::kBFloat16: return DType::kBF16;
    case torch::kLong: return DType::kI64;
    case torch::kInt: return DType::kI32;
    case torch::kShort: return DType::kI16;
    case torch::kChar: return DType::kI8;
    case torch::kByte: return DType::kU8;
    case torch::kBool: return DType::kBool;
    default: fail(context, ": dtype ", c10::toString(type), " cannot be stored in safetensors");
  }
}

torch::ScalarType to_scalar_type(safetensors::DType dtype) {
  switch (dtype) {
    case DType::kF64: return torch::kDouble;
    case DType::kF32: return torch::kFloat;
    case DType::kF16: return torch::kHalf;
    case DType::kBF16: return torch::kBFloat16;
    case DType::kI64: return torch::kLong;
    case DType::kI32: return torch::kInt;
    case DType::kI16: return torch::kShort;
    case DType::kI8: return torch::kChar;
    case DType::kU8: return torch::kByte;
    case DType::kBool: return torch::kBool;
  }
  fail("invalid safetensors dtype value ", static_cast<int>(dtype));
}

torch::Tensor to_tensor(const safetensors::File& file, const safetensors::TensorInfo& info, bool copy) {
  const auto bytes = file.bytes(info);
  const auto scalar_type = to_scalar_type(info.dtype);
  if (bytes.empty()) return torch::empty(info.shape, scalar_type);
  if (copy || !is_aligned(bytes.data(), safetensors::dtype_size(info.dtype))) {
    return copy_out(bytes, info);
  }
  // from_blob wants a mutable pointer; the pages are PROT_READ, so this is read-only in fact.
  auto* data = const_cast<std::byte*>(bytes.data());
  return torch::from_blob(
      data, info.shape, [keep = file.keepalive()](void*) {}, torch::TensorOptions().dtype(scalar_type));
}

torch::Tensor load_tensor(const safetensors::File& file, std::string_view name) {
  return to_tensor(file, file.at(name));
}

std::map<std::string, torch::Tensor> load_tensors(const std::filesystem::path& path) {
  const auto checkpoint = safetensors::Checkpoint::open(path);
  std::map<std::string, torch::Tensor> tensors;
  for (const auto& name : checkpoint.names()) {
    const auto ref = checkpoint.at(name);
    tensors.emplace(name, to_tensor(*ref.file, *ref.info));
  }
  return tensors;
}

void save_tensors(const std::filesystem::path& path, const std::vector<std::pair<std::string, torch::Tensor>>& tensors,
                  const std::map<std::string, std::string>& metadata) {
  std::vector<torch::Tensor> dense;  // owns the bytes that `views` point at until written
  std::vector<safetensors::TensorView> views;
  dense.reserve(tensors.size());
  views.reserve(tensors.size());
  for (const auto& [name, tensor] : tensors) {
    const std::string context = path.string() + ": tensor '" + name + "'";
    check(tensor.defined(), context, ": tensor is undefined");
    check(tensor.layout() == torch::kStrided, context, ": only dense tensors can be saved");
    const auto dtype = to_dtype(tensor.scalar_type(), context);
    // resolve_neg: a negative-bit view would otherwise be written un-negated.
    auto cpu = tensor.detach().to(torch::kCPU).resolve_neg().contiguous();
    views.push_back({name, dtype, cpu.sizes().vec(), {static_cast<const std::byte*>(cpu.data_ptr()), cpu.nbytes()}});
    dense.push_back(std::move(cpu));
  }
  safetensors::write(path, views, metadata);
}

}  // namespace fibertune
