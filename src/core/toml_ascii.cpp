// toml++ 3.3's non-ASCII workaround (core/toml_ascii.h); it goes when toml++ is fixed.
#include "core/toml_ascii.h"

#include <algorithm>
#include <cstdint>

#include <fmt/format.h>

#include "core/error.h"

namespace fibertune {

size_t utf8_error_offset(std::string_view text) {
  for (size_t i = 0; i < text.size();) {
    const auto byte = [&](size_t k) { return static_cast<unsigned char>(text[k]); };
    const unsigned char lead = byte(i);
    size_t length = 0;
    uint32_t code = 0, min = 0;
    if (lead < 0x80) {
      ++i;
      continue;
    } else if ((lead & 0xe0) == 0xc0) {
      length = 2, code = lead & 0x1f, min = 0x80;
    } else if ((lead & 0xf0) == 0xe0) {
      length = 3, code = lead & 0x0f, min = 0x800;
    } else if ((lead & 0xf8) == 0xf0) {
      length = 4, code = lead & 0x07, min = 0x10000;
    } else {
      return i;
    }
    if (i + length > text.size()) return i;
    for (size_t k = 1; k < length; ++k) {
      if ((byte(i + k) & 0xc0) != 0x80) return i;
      code = (code << 6) | (byte(i + k) & 0x3f);
    }
    if (code < min || code > 0x10ffff || (code >= 0xd800 && code <= 0xdfff)) return i;
    i += length;
  }
  return std::string_view::npos;
}

bool valid_utf8(std::string_view text) { return utf8_error_offset(text) == std::string_view::npos; }

namespace {

// The code point of the well-formed UTF-8 sequence at text[i] (advancing i past it).
uint32_t next_code_point(std::string_view text, size_t& i) {
  const auto lead = static_cast<unsigned char>(text[i]);
  const size_t length = lead < 0x80 ? 1 : lead < 0xe0 ? 2 : lead < 0xf0 ? 3 : 4;
  uint32_t code = length == 1 ? lead : lead & (0x7f >> length);
  for (size_t k = 1; k < length; ++k) code = (code << 6) | (static_cast<unsigned char>(text[i + k]) & 0x3f);
  i += length;
  return code;
}

std::string unicode_escape(uint32_t code) {
  return code <= 0xffff ? fmt::format("\\u{:04X}", code) : fmt::format("\\U{:08X}", code);
}

}  // namespace

std::string ascii_document(std::string_view document, const std::string& origin) {
  const auto line_of = [&](size_t offset) {
    return std::count(document.begin(), document.begin() + static_cast<std::ptrdiff_t>(offset), '\n') + 1;
  };
  if (const size_t bad = utf8_error_offset(document); bad != std::string_view::npos)
    fail(origin, ":", line_of(bad), ": malformed TOML: not valid UTF-8");
  enum class State { kCode, kComment, kBasic, kLiteral, kMultiBasic, kMultiLiteral };
  State state = State::kCode;
  const auto at = [&](size_t i, std::string_view what) { return document.substr(i, what.size()) == what; };
  // The closing delimiter of a multi-line string at i: three quotes, plus up to two more
  // before them that belong to the string ("""""  is two quotes, then the end).
  const auto closing = [&](size_t i, char quote) {
    size_t quotes = 0;
    while (quotes < 5 && i + quotes < document.size() && document[i + quotes] == quote) ++quotes;
    return quotes >= 3 ? quotes : 0;
  };
  std::string out;
  out.reserve(document.size());
  for (size_t i = 0; i < document.size();) {
    const char c = document[i];
    if (static_cast<unsigned char>(c) >= 0x80) {
      const size_t start = i;
      const uint32_t code = next_code_point(document, i);
      if (state == State::kCode)
        fail(origin, ":", line_of(start), ": malformed TOML: non-ASCII character outside a string or comment");
      if (state != State::kComment) out += unicode_escape(code);
      continue;
    }
    switch (state) {
      case State::kCode:
        if (c == '#') {
          state = State::kComment;
        } else if (at(i, "\"\"\"") || at(i, "'''")) {
          state = c == '"' ? State::kMultiBasic : State::kMultiLiteral;
          out += "\"\"\"";
          i += 3;
          continue;
        } else if (c == '"') {
          state = State::kBasic;
        } else if (c == '\'') {
          state = State::kLiteral;
          out += '"';
          ++i;
          continue;
        }
        break;
      case State::kComment:
        if (c == '\n') state = State::kCode;
        break;
      case State::kBasic:
      case State::kMultiBasic:
        if (c == '\\' && i + 1 < document.size() && static_cast<unsigned char>(document[i + 1]) < 0x80) {
          out += document.substr(i, 2);  // an escape (maybe of a quote), or a line continuation
          i += 2;
          continue;
        }
        if (state == State::kBasic && (c == '"' || c == '\n')) state = State::kCode;
        if (state == State::kMultiBasic) {
          if (const size_t quotes = closing(i, '"')) {
            out += document.substr(i, quotes);
            i += quotes;
            state = State::kCode;
            continue;
          }
        }
        break;
      case State::kLiteral:
        if (c == '\'' || c == '\n') {
          out += c == '\'' ? '"' : '\n';
          state = State::kCode;
          ++i;
          continue;
        }
        if (c == '\\' || c == '"') out += '\\';  // literal text in a basic string
        break;
      case State::kMultiLiteral:
        if (const size_t quotes = closing(i, '\'')) {
          out += std::string(quotes - 3, '\'') + "\"\"\"";
          i += quotes;
          state = State::kCode;
          continue;
        }
        if (c == '\\' || c == '"') out += '\\';
        break;
    }
    out += c;
    ++i;
  }
  return out;
}

}  // namespace fibertune
