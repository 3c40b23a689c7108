// The HDF5 library of a build without libhdf5: opening a file throws, saying so. The other
// members cannot be reached (there is no File to call them on) but must exist to link.
#include "core/error.h"
#include "io/hdf5/hdf5.h"

namespace fibertune::hdf5 {
namespace {

[[noreturn]] void not_built(const std::filesystem::path& path) {
  fail(path.string(), ": HDF5 support was not built (Debian: libhdf5-dev)");
}

}  // namespace

bool available() { return false; }

class File::Impl {};

File::File(const std::filesystem::path& path) : path_(path) { not_built(path); }
File::~File() = default;
File::File(File&&) noexcept = default;
File& File::operator=(File&&) noexcept = default;
ObjectKind File::kind(std::string_view) const { not_built(path_); }
std::vector<std::string> File::children(std::string_view) const { not_built(path_); }
std::vector<std::string> File::groups(std::string_view) const { not_built(path_); }
std::vector<std::string> File::datasets(std::string_view) const { not_built(path_); }
std::vector<std::string> File::attribute_names(std::string_view) const { not_built(path_); }
bool File::has_attribute(std::string_view, std::string_view) const { not_built(path_); }
Attribute File::attribute(std::string_view, std::string_view) const { not_built(path_); }
DatasetInfo File::dataset_info(std::string_view) const { not_built(path_); }
void File::read_into(std::string_view, ElementType, std::span<std::byte>) const { not_built(path_); }
std::vector<std::string> File::read_strings(std::string_view) const { not_built(path_); }

}  // namespace fibertune::hdf5
