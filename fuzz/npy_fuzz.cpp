// libFuzzer harness for the NumPy readers: the .npy header parser and decoder, the restricted
// unpickler, and the .npz (zip) directory and member reader. The first input byte picks the
// target, the rest is its input. Every input must either decode or fail with fibertune::Error;
// any other exception (which escapes and aborts), a crash, a sanitizer report or a broken
// invariant (which traps) is a bug.
#include <cstddef>
#include <cstdint>
#include <span>

#include "core/error.h"
#include "io/numpy/npy.h"
#include "io/numpy/pickle.h"
#include "io/numpy/zip.h"

namespace {

using namespace fibertune::numpy;

void fuzz_npy(std::span<const std::byte> bytes) {
  const NpyHeader header = parse_npy_header(bytes, "fuzz.npy");
  if (header.data_offset > bytes.size()) __builtin_trap();
  if (header.is_object) {
    decode_object_npy(bytes, "fuzz.npy");
    return;
  }
  const Array array = decode_npy(bytes, "fuzz.npy");
  if (array.bytes().size() != static_cast<size_t>(array.numel()) * dtype_size(array.dtype()) ||
      array.bytes().size() != bytes.size() - header.data_offset) {
    __builtin_trap();
  }
}

void fuzz_zip(std::span<const std::byte> bytes) {
  const ZipReader zip(bytes, "fuzz.npz");
  for (const ZipEntry& entry : zip.entries()) {
    try {
      if (zip.read(entry).size() != entry.uncompressed_size) __builtin_trap();
    } catch (const fibertune::Error&) {
      // One bad member does not stop the others from being read.
    }
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size == 0) return 0;
  const std::span<const std::byte> bytes(reinterpret_cast<const std::byte*>(data) + 1, size - 1);
  try {
    switch (data[0] % 3) {
      case 0: fuzz_npy(bytes); break;
      case 1: unpickle(bytes, "fuzz.pkl"); break;
      default: fuzz_zip(bytes); break;
    }
  } catch (const fibertune::Error&) {
    // Rejecting malformed input with a message is the expected outcome.
  }
  return 0;
}
