#include "core/limits.h"

#include <algorithm>
#include <cerrno>
#include <cstdlib>
#include <mutex>
#include <utility>

#include "core/error.h"

namespace fibertune {
namespace {

struct Field {
  const char* name;
  uint64_t Limits::*member;
};

constexpr Field kFields[] = {
    {"json_max_depth", &Limits::json_max_depth},
    {"json_max_bytes", &Limits::json_max_bytes},
    {"jsonl_max_bytes", &Limits::jsonl_max_bytes},
    {"safetensors_header_max_bytes", &Limits::safetensors_header_max_bytes},
    {"decode_floor_bytes", &Limits::decode_floor_bytes},
    {"decode_max_ratio", &Limits::decode_max_ratio},
    {"parquet_max_schema_elements", &Limits::parquet_max_schema_elements},
    {"parquet_max_schema_depth", &Limits::parquet_max_schema_depth},
    {"pickle_max_depth", &Limits::pickle_max_depth},
    {"npy_max_dims", &Limits::npy_max_dims},
    {"video_max_pixels", &Limits::video_max_pixels},
    {"path_template_max_width", &Limits::path_template_max_width},
};

std::string known_names() {
  std::string names;
  for (const auto& f : kFields) {
    if (!names.empty()) names += ", ";
    names += f.name;
  }
  return names;
}

// Parses "name=value" into the limits; source names where it came from in errors.
void apply(Limits& limits, std::string_view assignment, std::string_view source) {
  const auto eq = assignment.find('=');
  check(eq != std::string_view::npos, source, ": expected NAME=VALUE, got '", assignment, "'");
  const std::string name(assignment.substr(0, eq));
  const std::string value(assignment.substr(eq + 1));
  for (const auto& f : kFields) {
    if (name != f.name) continue;
    char* end = nullptr;
    errno = 0;
    const unsigned long long parsed = std::strtoull(value.c_str(), &end, 10);
    check(!value.empty() && value[0] != '-' && *end == '\0' && errno == 0 && parsed > 0, source, ": limit '", name,
          "' needs a positive integer, got '", value, "'");
    limits.*f.member = parsed;
    return;
  }
  fail(source, ": unknown limit '", name, "' (known: ", known_names(), ")");
}

Limits& process_limits() {
  static Limits limits = [] {
    Limits l;
    if (const char* env = std::getenv("FIBERTUNE_LIMITS")) {
      std::string_view rest(env);
      while (!rest.empty()) {
        const auto comma = rest.find(',');
        const auto item = rest.substr(0, comma);
        if (!item.empty()) apply(l, item, "FIBERTUNE_LIMITS");
        rest = comma == std::string_view::npos ? std::string_view{} : rest.substr(comma + 1);
      }
    }
    return l;
  }();
  return limits;
}

}  // namespace

const Limits& limits() { return process_limits(); }

void set_limit(std::string_view assignment) {
  apply(process_limits(), assignment, "--limit");
  const char* env = std::getenv("FIBERTUNE_LIMITS");
  std::string merged = env ? env : "";
  if (!merged.empty()) merged += ',';
  merged.append(assignment);
  ::setenv("FIBERTUNE_LIMITS", merged.c_str(), 1);
}

ScopedLimits::ScopedLimits() : saved_(process_limits()) {}
ScopedLimits::~ScopedLimits() { process_limits() = saved_; }
Limits* ScopedLimits::operator->() { return &process_limits(); }

std::string limit_hint(std::string_view name) {
  return detail::concat(" (the ", name, " limit; raise it with --limit ", name, "=N)");
}

std::vector<std::pair<std::string, uint64_t>> limit_values() {
  std::vector<std::pair<std::string, uint64_t>> values;
  for (const auto& f : kFields) values.emplace_back(f.name, limits().*f.member);
  return values;
}

DecodeBudget::DecodeBudget(std::string label, uint64_t file_bytes) : label_(std::move(label)), file_bytes_(file_bytes) {
  const auto& l = limits();
  const uint64_t scaled = file_bytes > UINT64_MAX / l.decode_max_ratio ? UINT64_MAX : file_bytes * l.decode_max_ratio;
  allowance_ = std::max(l.decode_floor_bytes, scaled);
}

void DecodeBudget::take(uint64_t bytes, std::string_view what) {
  if (bytes <= left()) {
    used_ += bytes;
    return;
  }
  // Name the limit that set the allowance: the floor for small files, the ratio for large ones.
  const bool floor_binds = allowance_ == limits().decode_floor_bytes;
  fail(label_, ": ", what, " needs ", bytes, " more bytes, over the decode budget of ", allowance_,
       " bytes for a file of ", file_bytes_, " bytes",
       limit_hint(floor_binds ? "decode_floor_bytes" : "decode_max_ratio"));
}

}  // namespace fibertune
