// The .npz format: a ZIP archive of .npy members, one per array, as np.savez and
// np.savez_compressed write it.
//
// ref: numpy.lib.npyio.savez — member "NAME.npy" holds array NAME; np.load(...).files lists
// the names without the ".npy" suffix.
#pragma once

#include <filesystem>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "core/mapped_file.h"
#include "io/numpy/array.h"
#include "io/numpy/zip.h"

namespace fibertune::numpy {

// An opened .npz: the file is mapped and its central directory parsed; each read() inflates
// and decodes one member, touching no other.
class NpzFile {
 public:
  // Throws fibertune::Error "PATH: ..." when the file cannot be opened or is not a valid zip.
  explicit NpzFile(const std::filesystem::path& path);

  const std::filesystem::path& path() const { return path_; }
  // Array names in archive order (member names with ".npy" removed).
  const std::vector<std::string>& names() const { return names_; }
  bool contains(std::string_view name) const;
  // Reads array `name` (with or without the ".npy" suffix). Throws "PATH: no array 'X' (has:
  // a, b)", or "PATH: member 'X.npy': ..." for any zip or .npy problem in that member,
  // including members that together inflate past the archive's decode budget (see ZipReader;
  // like it, not for concurrent calls).
  Array read(std::string_view name) const;

 private:
  const ZipEntry* find(std::string_view name) const;

  std::filesystem::path path_;
  std::unique_ptr<MappedFile> file_;  // on the heap, so zip_'s view survives moves
  ZipReader zip_;
  std::vector<std::string> names_;
};

}  // namespace fibertune::numpy
