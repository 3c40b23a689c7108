#include "tensor_dump.h"

#include "core/error.h"
#include "io/safetensors.h"
#include "nn/tensor_file.h"

namespace fibertune::cli {

TensorDump::TensorDump(const std::filesystem::path& path) : path_(path) {
  check(std::filesystem::exists(path), path.string(), ": no such file");
  const auto file = safetensors::File::open(path);
  metadata_ = file.metadata();
  for (const auto& info : file.tensors()) tensors_[info.name] = to_tensor(file, info);
}

const torch::Tensor& TensorDump::shaped(const std::string& name, const std::vector<int64_t>& dims,
                                        const std::string& labels) const {
  const auto it = tensors_.find(name);
  check(it != tensors_.end(), path_.string(), ": missing tensor '", name, "' ", labels);
  const auto& t = it->second;
  bool ok = t.dim() == static_cast<int64_t>(dims.size());
  for (size_t i = 0; ok && i < dims.size(); ++i) ok = dims[i] < 0 || t.size(i) == dims[i];
  check(ok, path_.string(), ": tensor '", name, "' has shape ", t.sizes(), ", expected ", labels, " = ",
        c10::IntArrayRef(dims), " (-1: any)");
  return t;
}

torch::Tensor TensorDump::get(const std::string& name, const std::vector<int64_t>& dims,
                              const std::string& labels) const {
  const auto& t = shaped(name, dims, labels);
  check(t.scalar_type() == torch::kFloat || t.scalar_type() == torch::kDouble, path_.string(), ": tensor '", name,
        "' has dtype ", t.scalar_type(), ", expected F32 or F64");
  check(torch::isfinite(t).all().item<bool>(), path_.string(), ": tensor '", name, "' has non-finite values");
  return t;
}

torch::Tensor TensorDump::get_integer(const std::string& name, const std::vector<int64_t>& dims,
                                      const std::string& labels) const {
  const auto& t = shaped(name, dims, labels);
  const auto type = t.scalar_type();
  check(type == torch::kByte || type == torch::kBool || type == torch::kInt || type == torch::kLong, path_.string(),
        ": tensor '", name, "' has dtype ", type, ", expected U8, BOOL, I32 or I64");
  return t;
}

double TensorDump::metadata_number(const std::string& key, double fallback) const {
  const auto it = metadata_.find(key);
  if (it == metadata_.end()) return fallback;
  try {
    size_t used = 0;
    const double value = std::stod(it->second, &used);
    if (used == it->second.size()) return value;
  } catch (const std::exception&) {}
  fail(path_.string(), ": __metadata__ '", key, "' = '", it->second, "' is not a number");
}

}  // namespace fibertune::cli
