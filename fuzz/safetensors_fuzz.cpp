// libFuzzer harness for safetensors::parse_header. Any input must either parse into a header
// that is consistent with the input, or fail with fibertune::Error. Any other exception (which
// escapes and aborts), a crash, a sanitizer report or a broken invariant (which traps) is a bug.
#include <cstddef>
#include <cstdint>
#include <set>
#include <span>

#include "core/error.h"
#include "io/safetensors.h"

namespace {

using fibertune::safetensors::Header;

// What every accepted header promises its users: ranges inside the data section, byte sizes that
// match shapes, unique names, and data-section order without overlaps.
bool is_consistent(const Header& header, uint64_t file_size) {
  if (header.data_offset < 8 || header.data_offset > file_size) return false;
  const uint64_t data_size = file_size - header.data_offset;
  std::set<std::string> names;
  uint64_t reached = 0;
  for (const auto& info : header.tensors) {
    if (info.begin > info.end || info.end > data_size) return false;
    const auto numel = static_cast<uint64_t>(info.numel());
    if (info.byte_size() != numel * fibertune::safetensors::dtype_size(info.dtype)) return false;
    if (!names.insert(info.name).second || info.name == "__metadata__") return false;
    if (info.byte_size() == 0) continue;
    if (info.begin < reached) return false;
    reached = info.end;
  }
  return true;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::span<const std::byte> bytes(reinterpret_cast<const std::byte*>(data), size);
  try {
    const Header header = fibertune::safetensors::parse_header(bytes, "fuzz-input");
    if (!is_consistent(header, size)) __builtin_trap();
  } catch (const fibertune::Error&) {
    // Rejecting malformed input with a message is the expected outcome.
  }
  return 0;
}
