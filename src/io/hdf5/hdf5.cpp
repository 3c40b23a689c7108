// HDF5 reading through libhdf5's C API (1.10 and later). Every handle is owned by an Hid, so
// no early return or exception leaks one; libhdf5's error stack is read into the message of
// the fibertune::Error and then cleared.
#include "io/hdf5/hdf5.h"

#include <hdf5.h>

#include <algorithm>
#include <cstring>
#include <utility>

#include "core/error.h"
#include "core/shape_text.h"

namespace fibertune::hdf5 {
namespace {

// Owns one libhdf5 identifier and closes it with the matching H5?close.
class Hid {
 public:
  using Closer = herr_t (*)(hid_t);
  Hid() = default;
  Hid(hid_t id, Closer close) : id_(id), close_(close) {}
  ~Hid() { reset(); }
  Hid(Hid&& other) noexcept : id_(std::exchange(other.id_, H5I_INVALID_HID)), close_(other.close_) {}
  Hid& operator=(Hid&& other) noexcept {
    if (this != &other) {
      reset();
      id_ = std::exchange(other.id_, H5I_INVALID_HID);
      close_ = other.close_;
    }
    return *this;
  }
  Hid(const Hid&) = delete;
  Hid& operator=(const Hid&) = delete;

  hid_t get() const { return id_; }
  bool valid() const { return id_ >= 0; }

 private:
  void reset() {
    if (id_ >= 0 && close_ != nullptr) close_(id_);
    id_ = H5I_INVALID_HID;
  }
  hid_t id_ = H5I_INVALID_HID;
  Closer close_ = nullptr;
};

// libhdf5 prints its error stack to stderr by default; the message goes into our errors
// instead. The setting is per thread in thread-safe builds, so every entry point calls this.
void quiet() { H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr); }

herr_t first_description(unsigned /*n*/, const H5E_error2_t* error, void* data) {
  auto* out = static_cast<std::string*>(data);
  if (out->empty() && error != nullptr && error->desc != nullptr) *out = error->desc;
  return 0;
}

// The innermost (most specific) message on libhdf5's error stack, which is then cleared.
std::string take_library_error() {
  std::string message;
  H5Ewalk2(H5E_DEFAULT, H5E_WALK_UPWARD, first_description, &message);
  H5Eclear2(H5E_DEFAULT);
  return message;
}

[[noreturn]] void fail_at(const std::string& where, const std::string& what) {
  const std::string detail = take_library_error();
  if (detail.empty()) fail(where, ": ", what);
  fail(where, ": ", what, " (libhdf5: ", detail, ")");
}

// "data/demo_0" from "/data/demo_0/"; "." for the root.
std::string normalise(std::string_view object) {
  while (!object.empty() && object.front() == '/') object.remove_prefix(1);
  while (!object.empty() && object.back() == '/') object.remove_suffix(1);
  return object.empty() ? std::string(".") : std::string(object);
}

ElementType classify(hid_t type) {
  const size_t size = H5Tget_size(type);
  switch (H5Tget_class(type)) {
    case H5T_INTEGER: {
      const bool is_signed = H5Tget_sign(type) == H5T_SGN_2;
      switch (size) {
        case 1: return is_signed ? ElementType::kInt8 : ElementType::kUInt8;
        case 2: return is_signed ? ElementType::kInt16 : ElementType::kUInt16;
        case 4: return is_signed ? ElementType::kInt32 : ElementType::kUInt32;
        case 8: return is_signed ? ElementType::kInt64 : ElementType::kUInt64;
        default: return ElementType::kOther;
      }
    }
    case H5T_FLOAT:
      if (size == 4) return ElementType::kFloat32;
      if (size == 8) return ElementType::kFloat64;
      return ElementType::kOther;
    case H5T_STRING: return ElementType::kString;
    default: return ElementType::kOther;
  }
}

bool is_integer(ElementType t) {
  return t != ElementType::kFloat32 && t != ElementType::kFloat64 && t != ElementType::kString &&
         t != ElementType::kOther;
}

size_t native_size(ElementType t) {
  switch (t) {
    case ElementType::kInt8:
    case ElementType::kUInt8: return 1;
    case ElementType::kInt16:
    case ElementType::kUInt16: return 2;
    case ElementType::kInt32:
    case ElementType::kUInt32:
    case ElementType::kFloat32: return 4;
    case ElementType::kInt64:
    case ElementType::kUInt64:
    case ElementType::kFloat64: return 8;
    default: return 0;
  }
}

hid_t native_type(ElementType t) {
  switch (t) {
    case ElementType::kInt8: return H5T_NATIVE_INT8;
    case ElementType::kInt16: return H5T_NATIVE_INT16;
    case ElementType::kInt32: return H5T_NATIVE_INT32;
    case ElementType::kInt64: return H5T_NATIVE_INT64;
    case ElementType::kUInt8: return H5T_NATIVE_UINT8;
    case ElementType::kUInt16: return H5T_NATIVE_UINT16;
    case ElementType::kUInt32: return H5T_NATIVE_UINT32;
    case ElementType::kUInt64: return H5T_NATIVE_UINT64;
    case ElementType::kFloat32: return H5T_NATIVE_FLOAT;
    case ElementType::kFloat64: return H5T_NATIVE_DOUBLE;
    default: return H5I_INVALID_HID;
  }
}

std::vector<int64_t> shape_of(hid_t space, const std::string& where) {
  const H5S_class_t cls = H5Sget_simple_extent_type(space);
  if (cls == H5S_NULL) return {0};
  const int rank = H5Sget_simple_extent_ndims(space);
  if (rank < 0) fail_at(where, "cannot read the dataspace");
  std::vector<hsize_t> dims(static_cast<size_t>(rank));
  if (rank > 0 && H5Sget_simple_extent_dims(space, dims.data(), nullptr) < 0)
    fail_at(where, "cannot read the dataspace");
  return {dims.begin(), dims.end()};
}

int64_t numel_of(const std::vector<int64_t>& shape) {
  int64_t n = 1;
  for (int64_t d : shape) n *= d;
  return n;
}

// Reads the strings of an attribute (is_attribute) or a dataset with string type `type`.
std::vector<std::string> read_string_values(hid_t object, bool is_attribute, hid_t type, hid_t space, size_t count,
                                            const std::string& where) {
  std::vector<std::string> out;
  out.reserve(count);
  Hid memtype(H5Tcopy(H5T_C_S1), H5Tclose);
  if (!memtype.valid()) fail_at(where, "cannot create a string type");
  H5Tset_cset(memtype.get(), H5Tget_cset(type));
  auto read = [&](void* buffer) {
    const herr_t status = is_attribute ? H5Aread(object, memtype.get(), buffer)
                                       : H5Dread(object, memtype.get(), H5S_ALL, H5S_ALL, H5P_DEFAULT, buffer);
    if (status < 0) fail_at(where, "cannot read the strings");
  };
  const htri_t variable = H5Tis_variable_str(type);
  if (variable < 0) fail_at(where, "cannot inspect the string type");
  if (variable > 0) {
    H5Tset_size(memtype.get(), H5T_VARIABLE);
    std::vector<char*> pointers(count, nullptr);
    read(pointers.data());
    for (char* p : pointers) out.emplace_back(p != nullptr ? p : "");
#if H5_VERSION_GE(1, 12, 0)
    H5Treclaim(memtype.get(), space, H5P_DEFAULT, pointers.data());
#else
    H5Dvlen_reclaim(memtype.get(), space, H5P_DEFAULT, pointers.data());
#endif
  } else {
    const size_t size = H5Tget_size(type);
    H5Tset_size(memtype.get(), size);
    H5Tset_strpad(memtype.get(), H5T_STR_NULLPAD);
    std::vector<char> bytes(count * size);
    if (!bytes.empty()) read(bytes.data());
    for (size_t i = 0; i < count; ++i) {
      const char* first = bytes.data() + i * size;
      out.emplace_back(first, strnlen(first, size));
    }
  }
  return out;
}

}  // namespace

bool available() { return true; }

class File::Impl {
 public:
  Hid file;

  std::string where(std::string_view object) const {
    const std::string name = normalise(object);
    return path_string + ": " + (name == "." ? std::string("/") : name);
  }

  std::string path_string;

  // Opens a group or dataset, throwing "PATH: OBJECT: no such group or dataset".
  Hid open_object(std::string_view object) const {
    quiet();
    if (kind_of(object) == ObjectKind::kMissing) fail(where(object), ": no such group or dataset");
    Hid id(H5Oopen(file.get(), normalise(object).c_str(), H5P_DEFAULT), H5Oclose);
    if (!id.valid()) fail_at(where(object), "cannot open");
    return id;
  }

  ObjectKind kind_of(std::string_view object) const {
    quiet();
    const std::string name = normalise(object);
    if (name != ".") {
      // H5Lexists needs every group on the way to exist, so test each prefix in turn.
      size_t end = 0;
      do {
        end = name.find('/', end + 1);
        const std::string prefix = name.substr(0, end);
        const htri_t exists = H5Lexists(file.get(), prefix.c_str(), H5P_DEFAULT);
        if (exists <= 0) {
          H5Eclear2(H5E_DEFAULT);
          return ObjectKind::kMissing;
        }
      } while (end != std::string::npos);
    }
    Hid id(H5Oopen(file.get(), name.c_str(), H5P_DEFAULT), H5Oclose);
    if (!id.valid()) {
      H5Eclear2(H5E_DEFAULT);  // a dangling soft or external link
      return ObjectKind::kOther;
    }
    switch (H5Iget_type(id.get())) {
      case H5I_GROUP: return ObjectKind::kGroup;
      case H5I_DATASET: return ObjectKind::kDataset;
      default: return ObjectKind::kOther;
    }
  }

  Hid open_dataset(std::string_view object) const {
    const ObjectKind kind = kind_of(object);
    if (kind == ObjectKind::kMissing) fail(where(object), ": no such dataset");
    if (kind != ObjectKind::kDataset) fail(where(object), ": is a group, not a dataset");
    Hid id(H5Dopen2(file.get(), normalise(object).c_str(), H5P_DEFAULT), H5Dclose);
    if (!id.valid()) fail_at(where(object), "cannot open the dataset");
    return id;
  }
};

File::File(const std::filesystem::path& path) : path_(path), impl_(std::make_unique<Impl>()) {
  quiet();
  impl_->path_string = path.string();
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) fail(path.string(), ": no such file");
  const htri_t is_hdf5 = H5Fis_hdf5(path.c_str());
  if (is_hdf5 <= 0) {
    H5Eclear2(H5E_DEFAULT);
    fail(path.string(), ": not an HDF5 file (no HDF5 superblock signature)");
  }
  impl_->file = Hid(H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose);
  if (!impl_->file.valid()) fail_at(path.string(), "cannot open the HDF5 file (truncated or corrupt?)");
}

File::~File() = default;
File::File(File&&) noexcept = default;
File& File::operator=(File&&) noexcept = default;

ObjectKind File::kind(std::string_view object) const { return impl_->kind_of(object); }

std::vector<std::string> File::children(std::string_view group) const {
  quiet();
  const ObjectKind kind = impl_->kind_of(group);
  if (kind == ObjectKind::kMissing) fail(impl_->where(group), ": no such group");
  if (kind != ObjectKind::kGroup) fail(impl_->where(group), ": is a dataset, not a group");
  Hid g(H5Gopen2(impl_->file.get(), normalise(group).c_str(), H5P_DEFAULT), H5Gclose);
  if (!g.valid()) fail_at(impl_->where(group), "cannot open the group");
  H5G_info_t info{};
  if (H5Gget_info(g.get(), &info) < 0) fail_at(impl_->where(group), "cannot list the group");
  std::vector<std::string> names;
  names.reserve(info.nlinks);
  for (hsize_t i = 0; i < info.nlinks; ++i) {
    const ssize_t length = H5Lget_name_by_idx(g.get(), ".", H5_INDEX_NAME, H5_ITER_INC, i, nullptr, 0, H5P_DEFAULT);
    if (length < 0) fail_at(impl_->where(group), "cannot list the group");
    std::string name(static_cast<size_t>(length) + 1, '\0');
    H5Lget_name_by_idx(g.get(), ".", H5_INDEX_NAME, H5_ITER_INC, i, name.data(), name.size(), H5P_DEFAULT);
    name.resize(static_cast<size_t>(length));
    names.push_back(std::move(name));
  }
  return names;
}

std::vector<std::string> File::groups(std::string_view group) const {
  std::vector<std::string> out;
  const std::string base = normalise(group);
  for (auto& name : children(group)) {
    if (kind(base == "." ? name : base + "/" + name) == ObjectKind::kGroup) out.push_back(name);
  }
  return out;
}

std::vector<std::string> File::datasets(std::string_view group) const {
  std::vector<std::string> out;
  const std::string base = normalise(group);
  for (auto& name : children(group)) {
    if (kind(base == "." ? name : base + "/" + name) == ObjectKind::kDataset) out.push_back(name);
  }
  return out;
}

namespace {
herr_t collect_attribute_name(hid_t, const char* name, const H5A_info_t*, void* data) {
  static_cast<std::vector<std::string>*>(data)->emplace_back(name);
  return 0;
}
}  // namespace

std::vector<std::string> File::attribute_names(std::string_view object) const {
  Hid id = impl_->open_object(object);
  std::vector<std::string> names;
  hsize_t index = 0;
  if (H5Aiterate2(id.get(), H5_INDEX_NAME, H5_ITER_INC, &index, collect_attribute_name, &names) < 0)
    fail_at(impl_->where(object), "cannot list the attributes");
  return names;
}

bool File::has_attribute(std::string_view object, std::string_view name) const {
  Hid id = impl_->open_object(object);
  const htri_t exists = H5Aexists(id.get(), std::string(name).c_str());
  if (exists < 0) fail_at(impl_->where(object), "cannot look up attribute '" + std::string(name) + "'");
  return exists > 0;
}

Attribute File::attribute(std::string_view object, std::string_view name) const {
  Attribute out;
  out.label = impl_->where(object) + ": attribute '" + std::string(name) + "'";
  if (!has_attribute(object, name)) {
    std::string list;
    for (const auto& n : attribute_names(object)) list += (list.empty() ? "" : ", ") + n;
    fail(impl_->where(object), ": no attribute '", name, "' (has: ", list.empty() ? "none" : list, ")");
  }
  Hid id = impl_->open_object(object);
  Hid attr(H5Aopen(id.get(), std::string(name).c_str(), H5P_DEFAULT), H5Aclose);
  if (!attr.valid()) fail_at(out.label, "cannot open");
  Hid type(H5Aget_type(attr.get()), H5Tclose);
  Hid space(H5Aget_space(attr.get()), H5Sclose);
  if (!type.valid() || !space.valid()) fail_at(out.label, "cannot read its type");
  out.type = classify(type.get());
  out.shape = shape_of(space.get(), out.label);
  const auto count = static_cast<size_t>(numel_of(out.shape));
  if (out.type == ElementType::kString) {
    out.strings = read_string_values(attr.get(), true, type.get(), space.get(), count, out.label);
  } else if (out.type == ElementType::kOther) {
    fail(out.label, ": has an unsupported type (not a number or string)");
  } else {
    out.numbers.resize(count);
    if (count > 0 && H5Aread(attr.get(), H5T_NATIVE_DOUBLE, out.numbers.data()) < 0) fail_at(out.label, "cannot read");
    if (is_integer(out.type)) {
      out.integers.resize(count);
      if (count > 0 && H5Aread(attr.get(), H5T_NATIVE_INT64, out.integers.data()) < 0)
        fail_at(out.label, "cannot read");
    }
  }
  return out;
}

DatasetInfo File::dataset_info(std::string_view object) const {
  Hid ds = impl_->open_dataset(object);
  Hid type(H5Dget_type(ds.get()), H5Tclose);
  Hid space(H5Dget_space(ds.get()), H5Sclose);
  if (!type.valid() || !space.valid()) fail_at(impl_->where(object), "cannot read the dataset's type");
  DatasetInfo info;
  info.type = classify(type.get());
  info.element_size = H5Tget_size(type.get());
  info.shape = shape_of(space.get(), impl_->where(object));
  return info;
}

void File::read_into(std::string_view object, ElementType as, std::span<std::byte> out) const {
  const DatasetInfo info = dataset_info(object);
  const std::string where = impl_->where(object);
  const auto refuse = [&] {
    fail(where, ": is ", element_type_name(info.type), ", cannot be read as ", element_type_name(as));
  };
  if (info.type == ElementType::kString || info.type == ElementType::kOther) refuse();
  if (as == ElementType::kString || as == ElementType::kOther) refuse();
  if (is_integer(as) && !is_integer(info.type)) refuse();
  const size_t expected = static_cast<size_t>(info.numel()) * native_size(as);
  check(out.size() == expected, where, ": buffer of ", out.size(), " bytes for ", shape_text(info.shape), " ",
        element_type_name(as), " (", expected, " bytes)");
  if (expected == 0) return;
  Hid ds = impl_->open_dataset(object);
  if (H5Dread(ds.get(), native_type(as), H5S_ALL, H5S_ALL, H5P_DEFAULT, out.data()) < 0)
    fail_at(where, "cannot read the data (truncated or corrupt file?)");
}

std::vector<std::string> File::read_strings(std::string_view object) const {
  Hid ds = impl_->open_dataset(object);
  Hid type(H5Dget_type(ds.get()), H5Tclose);
  Hid space(H5Dget_space(ds.get()), H5Sclose);
  const std::string where = impl_->where(object);
  if (!type.valid() || !space.valid()) fail_at(where, "cannot read the dataset's type");
  const ElementType t = classify(type.get());
  if (t != ElementType::kString) fail(where, ": is ", element_type_name(t), ", not strings");
  const auto count = static_cast<size_t>(numel_of(shape_of(space.get(), where)));
  return read_string_values(ds.get(), false, type.get(), space.get(), count, where);
}

}  // namespace fibertune::hdf5
