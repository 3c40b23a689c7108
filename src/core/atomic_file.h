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
void write_file_atomically(const std::filesystem::path& path, const std::function<void(std::ostream&)>& write);

// Convenience overload for content already in memory.
void write_file_atomically(const std::filesystem::path& path, std::string_view content);

// Moves the finished folder `from` to `to`. rename(2) puts it there only while `to` is missing or
// an empty directory, as the kernel sees it at that moment, so files that appeared in `to` since
// a caller's emptiness check are never deleted: that throws fibertune::Error naming `to`, and
// both folders stay. With `replace`, a non-empty `to` is swapped out atomically (renameat2's
// RENAME_EXCHANGE; rename aside where the filesystem lacks it) and then removed.
void publish_directory(const std::filesystem::path& from, const std::filesystem::path& to, bool replace);

// The same protocol for writers that need a path of their own rather than a stream (a video
// muxer that seeks, a format writer that streams): write and close path(), then commit().
class AtomicFile {
 public:
  // Picks ".<name>.tmp.<pid>.<n>" beside `target`; creates nothing yet.
  explicit AtomicFile(std::filesystem::path target);
  // Removes the temporary file unless commit() succeeded; `target` keeps its previous content.
  ~AtomicFile();
  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;

  const std::filesystem::path& path() const { return path_; }
  const std::filesystem::path& target() const { return target_; }

  // Flushes the (closed) temporary file to disk and renames it over the target, so the rename
  // cannot expose a file whose blocks are not on disk. Throws fibertune::Error naming the target.
  void commit();

 private:
  std::filesystem::path target_;
  std::filesystem::path path_;
  bool committed_ = false;
};

}  // namespace fibertune
