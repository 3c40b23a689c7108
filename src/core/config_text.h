// The text side of the run configuration (core/config.h), without toml++: key syntax,
// "did you mean" suggestions, and TOML text for values (escaping, the shortest float that reads
// back exactly, uint64 beyond TOML's signed range).
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

namespace fibertune::config_text {

// A bare TOML key part ([A-Za-z0-9_-]+), and a dotted key of them.
bool valid_key_part(std::string_view part);
bool valid_key(std::string_view key);
// `text` without leading and trailing blanks (space, tab, CR, LF).
std::string_view trim(std::string_view text);
// The closest of `candidates` to `typed`: within a third of its length in edits (at least 1,
// and fewer than its length, so "c" does not suggest "a"), or else the first with the same
// last part ("lr" -> "optim.lr"). Empty when none is near.
std::string closest(std::string_view typed, const std::vector<std::string>& candidates);
// `text` with control characters escaped as in a TOML basic string, so that it fits on one
// line; with a `quote_char` (not 0) it and backslashes are escaped too, making it the body of
// a TOML basic string.
std::string escape(std::string_view text, char quote_char);
// `text` as a TOML basic string: "...".
std::string quote(std::string_view text);
// The shortest text that reads back as exactly `value`, always a TOML float ("5.0", not "5").
std::string format_double(double value);
// TOML integers are signed 64-bit: larger values are written as a decimal string, which the
// uint64 binding also reads.
std::string format_uint64(uint64_t value);

template <typename T, typename F>
std::string format_list(const std::vector<T>& values, F format_one) {
  std::string out = "[";
  for (size_t i = 0; i < values.size(); ++i) {
    if (i) out += ", ";
    out += format_one(values[i]);
  }
  return out + "]";
}

}  // namespace fibertune::config_text
