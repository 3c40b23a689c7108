// Paths that come from file content — a dataset's data/video path templates and feature keys, a
// checkpoint's `last` link, a processor's tokenizer path, a shard name in a safetensors index —
// are checked here, so that a file from a stranger cannot make fibertune read or write outside
// the folder it came in. A path from the command line is the user's own and is not checked.
#pragma once

#include <filesystem>
#include <string>
#include <string_view>

namespace fibertune {

// Throws fibertune::Error "WHAT: path '...' ..." unless `relative` is non-empty, relative, free
// of NUL and control characters, and has no ".." component.
void check_relative_path(std::string_view relative, const std::string& what);

// A name used as one component of a path (a feature key in a video folder's name):
// check_relative_path, and neither '/' nor "." nor "..".
void check_path_component(std::string_view name, const std::string& what);

// root / relative after check_relative_path, refused when resolving the symbolic links that
// exist along it leads outside root.
std::filesystem::path resolve_under(const std::filesystem::path& root, std::string_view relative,
                                    const std::string& what);

// True when `path`, symbolic links resolved, is `root` or lies inside it.
bool lies_under(const std::filesystem::path& root, const std::filesystem::path& path);

}  // namespace fibertune
