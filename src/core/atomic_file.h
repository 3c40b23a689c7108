// Atomic file writes: a reader never sees a half-written file under the final name.
#pragma once

#include <filesystem>
#include <functional>
#include <ostream>
#include <string_view>

namespace fibertune {

// Calls write(stream) on a temporary file beside `path`, flushes it to disk, then renames it
// over `path`. On any failure (an exception from write, a full disk) the temporary file is
// removed, `path` keeps its previous content, and a fibertune::Error names the file.
void write_file_atomically(const std::filesystem::path& path,
                           const std::function<void(std::ostream&)>& write);

// Convenience overload for content already in memory.
void write_file_atomically(const std::filesystem::path& path, std::string_view content);

}  // namespace fibertune
