// A scratch folder under the system's temporary directory that removes itself, for work that
// needs files only for a moment (a codec round trip, a benchmark's synthetic videos).
#pragma once

#include <unistd.h>

#include <atomic>
#include <filesystem>
#include <string>
#include <system_error>

namespace fibertune {

class TempDir {
 public:
  // Creates TMP/<prefix>-<pid>-<n>, n counting the folders this process made.
  explicit TempDir(const std::string& prefix) {
    static std::atomic<uint64_t> made{0};
    path_ = std::filesystem::temp_directory_path() /
            (prefix + "-" + std::to_string(::getpid()) + "-" + std::to_string(made++));
    std::filesystem::create_directories(path_);
  }
  ~TempDir() {
    std::error_code ignored;
    std::filesystem::remove_all(path_, ignored);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;

  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

}  // namespace fibertune
