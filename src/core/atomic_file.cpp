#include "core/atomic_file.h"

#include <fcntl.h>
#include <stdio.h>  // renameat2 (glibc >= 2.28)
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <string>
#include <system_error>

#include "core/error.h"

namespace fibertune {
namespace {

std::filesystem::path temporary_sibling(const std::filesystem::path& path) {
  static std::atomic<unsigned> counter{0};
  // Appended piece by piece: GCC 12 warns falsely (-Wrestrict) on "." + std::string.
  std::string name = ".";
  name += path.filename().string();
  name += ".tmp.";
  name += std::to_string(::getpid());
  name += ".";
  name += std::to_string(counter++);
  return path.parent_path() / name;
}

}  // namespace

AtomicFile::AtomicFile(std::filesystem::path target) : target_(std::move(target)), path_(temporary_sibling(target_)) {}

AtomicFile::~AtomicFile() {
  if (committed_) return;
  std::error_code ignored;
  std::filesystem::remove(path_, ignored);
}

void AtomicFile::commit() {
  const int fd = ::open(path_.c_str(), O_RDONLY);
  if (fd < 0) fail(target_.string(), ": cannot reopen the temporary file for fsync: ", std::strerror(errno));
  const int error = ::fsync(fd) == 0 ? 0 : errno;
  ::close(fd);
  if (error != 0) fail(target_.string(), ": fsync failed: ", std::strerror(error));
  std::error_code ec;
  std::filesystem::rename(path_, target_, ec);
  if (ec) fail(target_.string(), ": cannot rename the temporary file into place: ", ec.message());
  committed_ = true;
}

void write_file_atomically(const std::filesystem::path& path, const std::function<void(std::ostream&)>& write) {
  AtomicFile file(path);
  {
    std::ofstream out(file.path(), std::ios::binary | std::ios::trunc);
    if (!out) fail(path.string(), ": cannot create temporary file ", file.path().string());
    write(out);
    out.flush();
    if (!out) fail(path.string(), ": write failed (disk full?)");
  }
  file.commit();
}

void write_file_atomically(const std::filesystem::path& path, std::string_view content) {
  write_file_atomically(
      path, [&](std::ostream& out) { out.write(content.data(), static_cast<std::streamsize>(content.size())); });
}

void publish_directory(const std::filesystem::path& from, const std::filesystem::path& to, bool replace) {
  namespace fs = std::filesystem;
  std::error_code ec;
  fs::rename(from, to, ec);
  if (!ec) return;
  const bool occupied = ec == std::errc::directory_not_empty || ec == std::errc::file_exists;
  check(occupied && replace, to.string(), ": cannot move ", from.string(), " into place (", ec.message(), ")");
#ifdef RENAME_EXCHANGE
  if (::renameat2(AT_FDCWD, from.c_str(), AT_FDCWD, to.c_str(), RENAME_EXCHANGE) == 0) {
    fs::remove_all(from);  // now the replaced folder
    return;
  }
#endif
  const fs::path aside = to.string() + ".old." + std::to_string(::getpid());
  fs::rename(to, aside);
  fs::rename(from, to);
  fs::remove_all(aside);
}

}  // namespace fibertune
