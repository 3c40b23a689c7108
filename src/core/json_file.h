// Bounded JSON: every JSON document fibertune reads from a file it did not write in this run
// (a dataset's meta/, a checkpoint, a policy config, a safetensors header) is parsed here, with
// limits enforced while parsing rather than after the fact, because a few hundred kilobytes of
// nesting or a FIFO in place of a file must not crash or hang the process:
//   - a nesting-depth limit, checked by a SAX pass before the document is built (our readers
//     and nlohmann's own recursive operations then never meet a deeper value);
//   - a byte limit, checked on the file's size before anything is read;
//   - optionally, duplicate object keys refused (nlohmann keeps the last one silently);
//   - files opened without blocking and refused unless they are regular files.
// Every SAX pass is linear in the text.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/limits.h"

namespace fibertune {

// Defaults from core/limits.h (json_max_depth, json_max_bytes).
struct JsonLimits {
  uint64_t max_depth = limits().json_max_depth;  // nested arrays/objects; the root is depth 1
  uint64_t max_bytes = limits().json_max_bytes;  // of the text (a file's size)
  bool reject_duplicate_keys = false;
};

// Parses text, or throws fibertune::Error "LABEL: ..." naming the limit or the syntax error
// ("not valid JSON: parse error at line 1, column 7: ...", "nests deeper than 64 levels").
nlohmann::json parse_json(std::string_view text, const std::string& label, const JsonLimits& limits = {});

// The whole text of a regular file of at most max_bytes (a FIFO, device or directory is refused
// without blocking).
std::string read_bounded_file(const std::filesystem::path& path, uint64_t max_bytes);

// read_bounded_file + parse_json, labelled with the path.
nlohmann::json read_json_file(const std::filesystem::path& path, const JsonLimits& limits = {});

// One JSON object per line (blank lines skipped), each within the limits; errors name the line.
std::vector<nlohmann::json> read_jsonl_file(const std::filesystem::path& path, const JsonLimits& limits = {});

}  // namespace fibertune
