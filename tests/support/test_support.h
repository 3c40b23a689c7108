// Helpers shared by the tests: a per-test temporary directory, raw file bytes and matching of
// one-line fibertune::Error messages.
#pragma once

#include <fcntl.h>
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cstdint>
#include <cstring>
#include <exception>
#include <filesystem>
#include <fstream>
#include <functional>
#include <string>
#include <string_view>
#include <vector>

#include "core/error.h"

namespace fibertune::testing {

// Runs `action`, which must throw a one-line fibertune::Error containing every one of `parts`.
inline void expect_error(const std::function<void()>& action, const std::vector<std::string>& parts) {
  try {
    action();
    ADD_FAILURE() << "no error; expected one containing '" << parts.front() << "'";
  } catch (const Error& error) {
    const std::string message = error.what();
    EXPECT_EQ(message.find('\n'), std::string::npos) << message;
    for (const std::string& part : parts) {
      EXPECT_NE(message.find(part), std::string::npos) << "'" << part << "' not in: " << message;
    }
  }
}

// The message of the fibertune::Error that `action` throws; "not a fibertune::Error: WHAT" for
// another exception and "(no fibertune::Error)" for none, so that a check on the result fails
// with a readable value.
template <typename Action>
std::string error_of(Action&& action) {
  try {
    action();
  } catch (const Error& error) {
    return error.what();
  } catch (const std::exception& error) {
    return std::string("not a fibertune::Error: ") + error.what();
  }
  return "(no fibertune::Error)";
}

// Gives each test an empty directory of its own, removed afterwards.
class TempDirTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    std::string name = std::string(info->test_suite_name()) + "_" + info->name();
    for (char& c : name) {
      if (c == '/') c = '_';  // parameterised test names contain slashes
    }
    dir_ = std::filesystem::temp_directory_path() / ("fibertune_" + name + "_" + std::to_string(::getpid()));
    std::filesystem::remove_all(dir_);
    std::filesystem::create_directories(dir_);
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }

  std::filesystem::path dir_;
};

// The 8-byte little-endian length `declared_length` followed by `header` and `data`.
inline std::string raw_file(std::string_view header, std::string_view data, uint64_t declared_length) {
  std::string bytes(8, '\0');
  std::memcpy(bytes.data(), &declared_length, 8);
  bytes.append(header);
  bytes.append(data);
  return bytes;
}

// A well-formed length prefix for `header`.
inline std::string raw_file(std::string_view header, std::string_view data = {}) {
  return raw_file(header, data, header.size());
}

inline void write_bytes(const std::filesystem::path& path, std::string_view bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  ASSERT_TRUE(out.good()) << path;
}

// The whole file (empty when it cannot be read).
inline std::string read_bytes(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

// Writes `prefix`, then `tail` at offset prefix.size() + hole, leaving the bytes between as a
// hole where the filesystem supports sparse files. Returns whether it did (few blocks used).
inline bool write_with_hole(const std::filesystem::path& path, std::string_view prefix, uint64_t hole,
                            std::string_view tail) {
  const int fd = ::open(path.c_str(), O_CREAT | O_WRONLY | O_TRUNC, 0644);
  EXPECT_GE(fd, 0) << path;
  EXPECT_EQ(::write(fd, prefix.data(), prefix.size()), static_cast<ssize_t>(prefix.size()));
  const auto tail_offset = static_cast<off_t>(prefix.size() + hole);
  EXPECT_EQ(::pwrite(fd, tail.data(), tail.size(), tail_offset), static_cast<ssize_t>(tail.size()));
  struct stat st {};
  EXPECT_EQ(::fstat(fd, &st), 0);
  ::close(fd);
  return static_cast<uint64_t>(st.st_blocks) * 512 < hole / 2;
}

// Whether files under `dir` can have holes, probed with a small file so that a filesystem
// without sparse files is not made to write gigabytes of zeros.
inline bool supports_sparse_files(const std::filesystem::path& dir) {
  const auto probe = dir / "sparse_probe";
  const bool sparse = write_with_hole(probe, "x", uint64_t{64} << 20, "y");
  std::filesystem::remove(probe);
  return sparse;
}

}  // namespace fibertune::testing
