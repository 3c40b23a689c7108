// Writes a small seed corpus of valid safetensors files for the fuzzer into the directory given
// as the only argument (created if needed), so that no binary seeds live in the repository.
#include <cstdio>
#include <filesystem>
#include <vector>

#include <fmt/format.h>

#include "core/error.h"
#include "io/safetensors.h"

namespace st = fibertune::safetensors;

int main(int argc, char** argv) {
  if (argc != 2) {
    fmt::print(stderr, "usage: {} OUTPUT_DIR\n", argv[0]);
    return 2;
  }
  try {
    const std::filesystem::path dir = argv[1];
    std::filesystem::create_directories(dir);
    const std::vector<std::byte> bytes(64, std::byte{0x3c});
    const auto first = [&](size_t n) { return std::span(bytes).first(n); };

    st::write(dir / "empty.safetensors", {});
    st::write(dir / "metadata.safetensors", {}, {{"eta", "0.0001"}, {"format", "pt"}});
    st::write(dir / "one.safetensors", {{"w", st::DType::kF32, {2, 3}, first(24)}});
    st::write(dir / "mixed.safetensors",
              {{"a.weight", st::DType::kF64, {2, 2}, first(32)},
               {"a.bias", st::DType::kBF16, {2}, first(4)},
               {"mask", st::DType::kBool, {3}, first(3)},
               {"scalar", st::DType::kI64, {}, first(8)},
               {"empty", st::DType::kI8, {0, 4}, {}},
               {"ids", st::DType::kI32, {1, 2}, first(8)}},
              {{"k", "3"}});
    std::vector<st::TensorView> every_dtype;
    for (auto dtype : {st::DType::kF64, st::DType::kF32, st::DType::kF16, st::DType::kBF16, st::DType::kI64,
                       st::DType::kI32, st::DType::kI16, st::DType::kI8, st::DType::kU8, st::DType::kBool}) {
      every_dtype.push_back({std::string(st::dtype_name(dtype)), dtype, {1}, first(st::dtype_size(dtype))});
    }
    st::write(dir / "dtypes.safetensors", every_dtype);
  } catch (const fibertune::Error& e) {
    fmt::print(stderr, "{}\n", e.what());
    return 1;
  }
  return 0;
}
