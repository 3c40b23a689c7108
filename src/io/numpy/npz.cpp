#include "io/numpy/npz.h"

#include "core/error.h"
#include "io/numpy/npy.h"

namespace fibertune::numpy {

namespace {

constexpr std::string_view kSuffix = ".npy";

std::string strip_suffix(std::string_view name) {
  if (name.size() >= kSuffix.size() && name.substr(name.size() - kSuffix.size()) == kSuffix) {
    name.remove_suffix(kSuffix.size());
  }
  return std::string(name);
}

}  // namespace

NpzFile::NpzFile(const std::filesystem::path& path)
    : path_(path), file_(std::make_unique<MappedFile>(path)), zip_(file_->bytes(), path.string()) {
  for (const ZipEntry& entry : zip_.entries()) names_.push_back(strip_suffix(entry.name));
}

const ZipEntry* NpzFile::find(std::string_view name) const {
  if (const ZipEntry* entry = zip_.find(std::string(name) + std::string(kSuffix))) return entry;
  return zip_.find(name);
}

bool NpzFile::contains(std::string_view name) const { return find(name) != nullptr; }

Array NpzFile::read(std::string_view name) const {
  const ZipEntry* entry = find(name);
  if (entry == nullptr) {
    std::string known;
    for (const std::string& candidate : names_) known += (known.empty() ? "" : ", ") + candidate;
    fail(path_.string(), ": no array '", name, "' (has: ", known, ")");
  }
  const std::vector<std::byte> bytes = zip_.read(*entry);
  return decode_npy(bytes, path_.string() + ": member '" + entry->name + "'");
}

}  // namespace fibertune::numpy
