#include "core/safe_path.h"

#include <algorithm>
#include <system_error>

#include "core/error.h"
#include "core/log.h"

namespace fibertune {
namespace fs = std::filesystem;
namespace {

// Messages quote at most this much of a path from a file.
std::string quoted(std::string_view text) {
  constexpr size_t kMax = 200;
  std::string out = "'";
  out += printable(text.substr(0, kMax));
  out += text.size() > kMax ? "...'" : "'";
  return out;
}

bool has_control_character(std::string_view text) {
  return std::any_of(text.begin(), text.end(),
                     [](char c) { return static_cast<unsigned char>(c) < 0x20 || c == 0x7f; });
}

// Absolute, with the symbolic links that exist resolved.
fs::path resolved(const fs::path& path) {
  std::error_code ec;
  fs::path out = fs::weakly_canonical(fs::absolute(path), ec);
  return ec ? fs::absolute(path).lexically_normal() : out;
}

}  // namespace

void check_relative_path(std::string_view relative, const std::string& what) {
  check(!relative.empty(), what, ": the path is empty");
  check(!has_control_character(relative), what, ": path ", quoted(relative), " has a control character");
  const fs::path path(relative);
  check(path.is_relative(), what, ": path ", quoted(relative), " is absolute; expected a path inside the folder");
  for (const auto& part : path) check(part != "..", what, ": path ", quoted(relative), " climbs out with '..'");
}

void check_path_component(std::string_view name, const std::string& what) {
  check_relative_path(name, what);
  check(name.find('/') == std::string_view::npos && name != ".", what, ": ", quoted(name),
        " must be a single file name (no '/', not '.')");
}

bool lies_under(const fs::path& root, const fs::path& path) {
  const fs::path r = resolved(root);
  const fs::path p = resolved(path);
  const auto r_end = std::mismatch(r.begin(), r.end(), p.begin(), p.end()).first;
  // weakly_canonical keeps a trailing empty component for "dir/": whatever follows matches it.
  return r_end == r.end() || (std::next(r_end) == r.end() && r_end->empty());
}

fs::path resolve_under(const fs::path& root, std::string_view relative, const std::string& what) {
  check_relative_path(relative, what);
  fs::path path = root / fs::path(relative);
  check(lies_under(root, path), what, ": path ", quoted(relative), " leads outside ", root.string(),
        " through a symbolic link");
  return path;
}

}  // namespace fibertune
