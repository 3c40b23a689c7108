// Limits on what a file from a stranger may make fibertune allocate or do.
//
// Every size a decoder takes from file content (a page's value count, a declared decompressed
// size, a schema's element count, a pickle's opcode stream) is checked against these before it
// is allocated. They are named here, in one place, so that a user whose real dataset exceeds one
// can see which and raise it:
//
//   fibertune --limit decode_max_ratio=256 train ...        (repeatable; also FIBERTUNE_LIMITS)
//
// Child processes (compare, demo, data-parallel ranks) inherit the overrides through the
// FIBERTUNE_LIMITS environment variable ("name=value,name=value"), which --limit extends.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

namespace fibertune {

struct Limits {
  // JSON text (core/json_file.h).
  uint64_t json_max_depth = 64;                         // nested arrays/objects, the root is 1
  uint64_t json_max_bytes = uint64_t{64} << 20;         // one document
  uint64_t jsonl_max_bytes = uint64_t{1} << 30;         // one .jsonl table
  uint64_t safetensors_header_max_bytes = 100'000'000;  // the reference implementation's cap

  // Decoded bytes per input file (Parquet, .npz, pickles): every file may decode to
  // decode_floor_bytes, and beyond that to decode_max_ratio times its own size. Real LeRobot
  // tables decode to 1-10x their size; constant columns run-length encode far better, which the
  // floor covers.
  uint64_t decode_floor_bytes = uint64_t{256} << 20;
  uint64_t decode_max_ratio = 64;

  // Structure.
  uint64_t parquet_max_schema_elements = 65536;
  uint64_t parquet_max_schema_depth = 64;
  uint64_t pickle_max_depth = 200;
  uint64_t npy_max_dims = 64;                         // NumPy 2's NPY_MAXDIMS
  uint64_t video_max_pixels = uint64_t{8192} * 8192;  // a video frame's or image's width x height
  uint64_t path_template_max_width = 20;
};

// The process's limits: the defaults above with FIBERTUNE_LIMITS applied (read once).
const Limits& limits();

// Applies "name=value" (--limit) to this process and to FIBERTUNE_LIMITS for its children.
// Throws fibertune::Error naming the known limits on an unknown name or a bad value.
void set_limit(std::string_view assignment);

// Changes this process's limits for a scope and restores them on destruction (tests; the
// environment is left alone): ScopedLimits l; l->decode_floor_bytes = 1 << 20;
class ScopedLimits {
 public:
  ScopedLimits();
  ~ScopedLimits();
  ScopedLimits(const ScopedLimits&) = delete;
  ScopedLimits& operator=(const ScopedLimits&) = delete;
  Limits* operator->();

 private:
  Limits saved_;
};

// " (the NAME limit; raise it with --limit NAME=N)": appended to every message a limit causes.
std::string limit_hint(std::string_view name);

// One file's decode allowance: max(decode_floor_bytes, decode_max_ratio x file_bytes). Decoders
// take() bytes before allocating them; the first request past the allowance throws
// "LABEL: WHAT needs N more bytes, over the decode budget of M bytes for a file of S bytes (...)",
// the hint naming decode_floor_bytes or decode_max_ratio, whichever set M.
class DecodeBudget {
 public:
  DecodeBudget(std::string label, uint64_t file_bytes);
  void take(uint64_t bytes, std::string_view what);
  uint64_t left() const { return allowance_ - used_; }
  uint64_t allowance() const { return allowance_; }

 private:
  std::string label_;
  uint64_t file_bytes_;
  uint64_t allowance_;
  uint64_t used_ = 0;
};

// The known limit names with their current values, for --help and error messages.
std::vector<std::pair<std::string, uint64_t>> limit_values();

}  // namespace fibertune
