// UTF-8 checks and the ASCII rewrite of TOML text that toml++ 3.3 (Debian 12) needs.
//
// toml++ 3.3 classifies non-ASCII characters with functions that reach __builtin_unreachable
// for most code points (U+00A0-U+0499 among them; upstream marzer/tomlplusplus#295 and #190,
// fixed after 3.3), which is undefined behaviour, and it does so not only outside strings but
// also while scanning malformed values and string line continuations. So core/config.cpp never
// shows it a non-ASCII byte. This file goes when the toml++ it works around does.
#pragma once

#include <cstddef>
#include <string>
#include <string_view>

namespace fibertune {

// The offset of the first byte of `text` that is not well-formed UTF-8 (an overlong form, a
// surrogate, a code point past U+10FFFF, a truncated sequence), or npos.
size_t utf8_error_offset(std::string_view text);

// TOML documents are UTF-8, so only such text can be written back by Config::to_toml().
bool valid_utf8(std::string_view text);

// `document` rewritten in ASCII with the same meaning, or fibertune::Error naming `origin` and
// the line: in basic strings non-ASCII characters become \u escapes, literal strings become
// basic strings (escaping '\' and '"'), non-ASCII text in comments is dropped, and anywhere
// else (where TOML allows none) it is an error, as is invalid UTF-8. Lines stay where they were.
std::string ascii_document(std::string_view document, const std::string& origin);

}  // namespace fibertune
