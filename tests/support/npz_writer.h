// ZIP and .npz archives for the tests, written with libzip: an implementation independent of
// the reader under test (io/numpy/zip.h), so that a misreading of the format cannot hide behind
// a writer that shares it. Members are written as np.savez (stored) or np.savez_compressed
// (deflated) writes them: one NAME.npy per array, in the given order.
#pragma once

#include <unistd.h>
#include <zip.h>

#include <cstddef>
#include <filesystem>
#include <stdexcept>
#include <string>
#include <vector>

#include "io/numpy/array.h"
#include "io/numpy/npy.h"
#include "support/test_support.h"

namespace fibertune::testing {

enum class ZipMethod { kStored, kDeflated };

struct ZipMember {
  std::string name;
  std::vector<std::byte> data;
};

// Writes `members` to `path` (libzip writes a temporary file beside it and renames it into
// place at zip_close). Throws std::runtime_error with libzip's message on any failure.
inline void write_zip(const std::filesystem::path& path, const std::vector<ZipMember>& members,
                      ZipMethod method = ZipMethod::kStored) {
  int code = 0;
  zip_t* archive = zip_open(path.c_str(), ZIP_CREATE | ZIP_TRUNCATE, &code);
  if (archive == nullptr)
    throw std::runtime_error(path.string() + ": zip_open failed with libzip error " + std::to_string(code));
  const auto fail = [&](const std::string& what) {
    const std::string message = path.string() + ": " + what + ": " + zip_strerror(archive);
    zip_discard(archive);
    throw std::runtime_error(message);
  };
  for (const ZipMember& member : members) {
    // The buffers outlive the archive handle: libzip reads them at zip_close.
    zip_source_t* source = zip_source_buffer(archive, member.data.data(), member.data.size(), 0);
    if (source == nullptr) fail("zip_source_buffer");
    const zip_int64_t index = zip_file_add(archive, member.name.c_str(), source, 0);
    if (index < 0) {
      zip_source_free(source);
      fail("zip_file_add '" + member.name + "'");
    }
    const zip_int32_t compression = method == ZipMethod::kDeflated ? ZIP_CM_DEFLATE : ZIP_CM_STORE;
    if (zip_set_file_compression(archive, index, compression, 0) != 0) fail("zip_set_file_compression");
  }
  if (zip_close(archive) != 0) fail("zip_close");
}

// The bytes of the archive write_zip() writes.
inline std::string zip_bytes(const std::vector<ZipMember>& members, ZipMethod method = ZipMethod::kStored) {
  static int written = 0;
  const auto path = std::filesystem::temp_directory_path() /
                    ("fibertune_zip_" + std::to_string(::getpid()) + "_" + std::to_string(written++) + ".zip");
  write_zip(path, members, method);
  std::string bytes = read_bytes(path);
  std::filesystem::remove(path);
  return bytes;
}

struct NpzMember {
  std::string name;  // written as member NAME.npy
  const numpy::Array& array;
};

inline void write_npz(const std::filesystem::path& path, const std::vector<NpzMember>& arrays,
                      ZipMethod method = ZipMethod::kStored) {
  std::vector<ZipMember> members;
  for (const NpzMember& a : arrays) members.push_back({a.name + ".npy", numpy::encode_npy(a.array)});
  write_zip(path, members, method);
}

}  // namespace fibertune::testing
