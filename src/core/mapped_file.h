// A whole file mapped read-only into memory, so that readers can parse it as one byte span
// while the kernel pages in only what they touch (one .npz member, one tensor, one column chunk).
#pragma once

#include <cstddef>
#include <filesystem>
#include <span>

namespace fibertune {

class MappedFile {
 public:
  // Throws fibertune::Error "PATH: cannot open: REASON" (or cannot map).
  explicit MappedFile(const std::filesystem::path& path);
  MappedFile(const MappedFile&) = delete;
  MappedFile& operator=(const MappedFile&) = delete;
  ~MappedFile();

  // Valid while this object lives. Truncating the file meanwhile is undefined (SIGBUS).
  std::span<const std::byte> bytes() const { return {data_, size_}; }

 private:
  const std::byte* data_ = nullptr;
  size_t size_ = 0;
};

}  // namespace fibertune
