#include "io/safetensors.h"

#include <fmt/format.h>
#include <algorithm>
#include <array>
#include <bit>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <set>
#include <tuple>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/json.h"
#include "core/json_file.h"
#include "core/mapped_file.h"
#include "core/safe_path.h"
#include "core/shape_text.h"

namespace fibertune::safetensors {

// The header length and the tensor bytes are stored little-endian; we read and write them with
// plain memcpy, so a big-endian host would need byte swapping that is not implemented.
static_assert(std::endian::native == std::endian::little, "safetensors I/O assumes little-endian");

namespace fs = std::filesystem;
using Json = nlohmann::json;

namespace {

// The header size limit (core/limits.h, the reference implementation's 100 MB) bounds what a
// hostile header can make us allocate; real headers nest 3 levels deep, within json_max_depth.
uint64_t max_header_bytes() { return limits().safetensors_header_max_bytes; }
constexpr std::string_view kMetadataKey = "__metadata__";
// Error messages quote names and JSON tokens from the file, which can be arbitrarily long.
constexpr size_t kMaxQuoted = 200;

struct DTypeEntry {
  DType dtype;
  std::string_view name;
  size_t size;
};

constexpr std::array<DTypeEntry, 10> kDTypes = {{
    {DType::kF64, "F64", 8},
    {DType::kF32, "F32", 4},
    {DType::kF16, "F16", 2},
    {DType::kBF16, "BF16", 2},
    {DType::kI64, "I64", 8},
    {DType::kI32, "I32", 4},
    {DType::kI16, "I16", 2},
    {DType::kI8, "I8", 1},
    {DType::kU8, "U8", 1},
    {DType::kBool, "BOOL", 1},
}};

const DTypeEntry& dtype_entry(DType dtype) {
  for (const auto& entry : kDTypes) {
    if (entry.dtype == dtype) return entry;
  }
  fail("safetensors: invalid DType value ", static_cast<int>(dtype));
}

// 'text' for an error message: control characters escaped so the message stays on one line,
// and shortened, since names in a hostile file can be megabytes long.
std::string quote(std::string_view text) {
  std::string out = "'";
  for (const char c : text.substr(0, kMaxQuoted)) {
    if (static_cast<unsigned char>(c) >= 0x20 && c != 0x7f) {
      out += c;
    } else {
      out += fmt::format("\\x{:02x}", static_cast<unsigned char>(c));
    }
  }
  return out + (text.size() > kMaxQuoted ? "...'" : "'");
}

// Running product of the dimensions; false if it overflows int64 at any step.
bool multiply_shape(const std::vector<int64_t>& shape, int64_t* numel) {
  int64_t product = 1;
  for (int64_t dim : shape) {
    if (__builtin_mul_overflow(product, dim, &product)) return false;
  }
  *numel = product;
  return true;
}

// numel * dtype size, or false if either overflows.
bool checked_byte_size(const std::vector<int64_t>& shape, DType dtype, uint64_t* bytes) {
  int64_t numel = 0;
  return multiply_shape(shape, &numel) && numel >= 0 &&
         !__builtin_mul_overflow(static_cast<uint64_t>(numel), dtype_size(dtype), bytes);
}

// nlohmann keeps the last of duplicate keys silently, which for a header would hide a tensor.
Json parse_json_strict(std::string_view text, const std::string& label, std::string_view what) {
  JsonLimits limits;
  limits.max_bytes = max_header_bytes();
  limits.reject_duplicate_keys = true;
  return parse_json(text, label + ": " + std::string(what), limits);
}

std::vector<int64_t> parse_shape(const Json& value, const std::string& where) {
  check(value.is_array(), where, ": \"shape\" must be an array of integers");
  std::vector<int64_t> shape;
  shape.reserve(value.size());
  for (const auto& dim : value) {
    check(dim.is_number_integer(), where, ": \"shape\" must be an array of integers, not ", dim.type_name());
    if (dim.is_number_unsigned()) {
      const auto size = dim.get<uint64_t>();
      check(size <= static_cast<uint64_t>(std::numeric_limits<int64_t>::max()), where, ": dimension ", size,
            " overflows int64");
      shape.push_back(static_cast<int64_t>(size));
    } else {
      const auto size = dim.get<int64_t>();
      check(size >= 0, where, ": negative dimension ", size);
      shape.push_back(size);
    }
  }
  return shape;
}

TensorInfo parse_tensor(const std::string& name, const Json& entry, uint64_t data_size, const std::string& label) {
  const std::string where = label + ": tensor " + quote(name);
  check(entry.is_object(), where, ": entry must be an object, not ", entry.type_name());
  TensorInfo info;
  info.name = name;

  const Json& dtype = json::field(entry, "dtype", where);
  check(dtype.is_string(), where, ": \"dtype\" must be a string");
  info.dtype = parse_dtype(dtype.get_ref<const std::string&>(), where);

  info.shape = parse_shape(json::field(entry, "shape", where), where);
  uint64_t expected = 0;
  if (!checked_byte_size(info.shape, info.dtype, &expected)) {
    fail(where, ": shape ", shape_text(info.shape), " overflows a 64-bit byte count");
  }

  const Json& offsets = json::field(entry, "data_offsets", where);
  check(offsets.is_array() && offsets.size() == 2 && offsets[0].is_number_unsigned() && offsets[1].is_number_unsigned(),
        where, ": \"data_offsets\" must be [begin, end] with non-negative integers");
  info.begin = offsets[0].get<uint64_t>();
  info.end = offsets[1].get<uint64_t>();
  check(info.begin <= info.end, where, ": data_offsets [", info.begin, ", ", info.end, "] have begin after end");
  check(info.end <= data_size, where, ": data_offsets end ", info.end, " is beyond the data section (", data_size,
        " bytes)");
  if (info.byte_size() != expected) {
    fail(where, ": data_offsets span ", info.byte_size(), " bytes but shape ", shape_text(info.shape), " of ",
         dtype_name(info.dtype), " needs ", expected);
  }
  return info;
}

std::map<std::string, std::string> parse_metadata(const Json& value, const std::string& label) {
  check(value.is_object(), label, ": \"", kMetadataKey, "\" must be an object of strings");
  std::map<std::string, std::string> metadata;
  for (const auto& [key, item] : value.items()) {
    if (!item.is_string()) {
      fail(label, ": ", kMetadataKey, " value of ", quote(key), " must be a string, not ", item.type_name());
    }
    metadata.emplace(key, item.get<std::string>());
  }
  return metadata;
}

// Sorts into data-section order and rejects tensors whose byte ranges share any byte.
void sort_and_check_overlaps(std::vector<TensorInfo>& tensors, const std::string& label) {
  std::sort(tensors.begin(), tensors.end(), [](const TensorInfo& a, const TensorInfo& b) {
    return std::tie(a.begin, a.end, a.name) < std::tie(b.begin, b.end, b.name);
  });
  const TensorInfo* previous = nullptr;  // the last non-empty range: it reaches furthest
  for (const auto& tensor : tensors) {
    if (tensor.byte_size() == 0) continue;
    if (previous != nullptr && tensor.begin < previous->end) {
      fail(label, ": tensors ", quote(previous->name), " and ", quote(tensor.name), " overlap in the data section");
    }
    previous = &tensor;
  }
}

// Index "metadata" values are usually numbers ({"total_size": 123}); keep them as JSON text.
std::map<std::string, std::string> parse_index_metadata(const Json& index, const std::string& label) {
  std::map<std::string, std::string> metadata;
  const auto it = index.find("metadata");
  if (it == index.end() || it->is_null()) return metadata;
  check(it->is_object(), label, ": \"metadata\" must be an object");
  for (const auto& [key, value] : it->items()) {
    metadata.emplace(key, value.is_string() ? value.get<std::string>() : value.dump());
  }
  return metadata;
}

File open_shard(const fs::path& index_path, const std::string& shard, const std::string& tensor) {
  const std::string label = index_path.string();
  const fs::path full =
      resolve_under(index_path.parent_path(), shard, label + ": shard " + quote(shard) + " of tensor " + quote(tensor));
  std::error_code ec;
  if (!fs::is_regular_file(full, ec)) {
    fail(label, ": shard ", quote(shard), " of tensor ", quote(tensor), " not found at ", full.string());
  }
  return File::open(full);
}

bool is_valid_utf8(const std::string& text) {
  try {
    (void)Json(text).dump();
    return true;
  } catch (const Json::type_error&) {
    return false;
  }
}

// Validates every view and builds the header JSON, padded with spaces to a multiple of 8 so
// that the data section (which follows the 8-byte length) is 8-byte aligned.
std::string encode_header(const std::vector<TensorView>& tensors, const std::map<std::string, std::string>& metadata,
                          const std::string& label) {
  nlohmann::ordered_json header = nlohmann::ordered_json::object();
  for (const auto& [key, value] : metadata) {
    if (!is_valid_utf8(key) || !is_valid_utf8(value)) {
      fail(label, ": metadata key ", quote(key), " or its value is not valid UTF-8");
    }
  }
  if (!metadata.empty()) header[std::string(kMetadataKey)] = metadata;

  std::set<std::string_view> names;
  uint64_t offset = 0;
  for (const auto& tensor : tensors) {
    const std::string where = label + ": tensor " + quote(tensor.name);
    check(tensor.name != kMetadataKey, where, ": the name is reserved for metadata");
    if (!names.insert(tensor.name).second) {
      fail(label, ": duplicate tensor name ", quote(tensor.name));
    }
    check(is_valid_utf8(tensor.name), where, ": the name is not valid UTF-8");
    for (int64_t dim : tensor.shape) check(dim >= 0, where, ": negative dimension ", dim);
    uint64_t expected = 0;
    if (!checked_byte_size(tensor.shape, tensor.dtype, &expected)) {
      fail(where, ": shape ", shape_text(tensor.shape), " overflows a 64-bit byte count");
    }
    if (expected != tensor.bytes.size()) {
      fail(where, ": shape ", shape_text(tensor.shape), " of ", dtype_name(tensor.dtype), " needs ", expected,
           " bytes but ", tensor.bytes.size(), " were given");
    }
    header[tensor.name] = {{"dtype", std::string(dtype_name(tensor.dtype))},
                           {"shape", tensor.shape},
                           {"data_offsets", {offset, offset + expected}}};
    offset += expected;
  }
  std::string text = header.dump();
  text.append((8 - text.size() % 8) % 8, ' ');
  return text;
}

}  // namespace

size_t dtype_size(DType dtype) { return dtype_entry(dtype).size; }

std::string_view dtype_name(DType dtype) { return dtype_entry(dtype).name; }

DType parse_dtype(std::string_view name, const std::string& context) {
  for (const auto& entry : kDTypes) {
    if (entry.name == name) return entry.dtype;
  }
  std::string known;
  for (const auto& entry : kDTypes) known += (known.empty() ? "" : ", ") + std::string(entry.name);
  fail(context, ": unknown dtype ", quote(name), " (supported: ", known, ")");
}

int64_t TensorInfo::numel() const {
  int64_t numel = 0;
  if (!multiply_shape(shape, &numel)) {
    fail("tensor ", quote(name), ": shape ", shape_text(shape), " overflows int64");
  }
  return numel;
}

Header parse_header(std::span<const std::byte> file_bytes, const std::string& file_label) {
  const uint64_t file_size = file_bytes.size();
  check(file_size >= 8, file_label, ": file is ", file_size, " bytes, too short for the 8-byte header length");
  uint64_t header_size = 0;
  std::memcpy(&header_size, file_bytes.data(), sizeof header_size);
  check(header_size > 0, file_label, ": header length is 0");
  check(header_size <= max_header_bytes(), file_label, ": header length ", header_size, " exceeds the limit of ",
        max_header_bytes(), " bytes", limit_hint("safetensors_header_max_bytes"));
  check(header_size <= file_size - 8, file_label, ": header length ", header_size, " runs past the end of the file (",
        file_size, " bytes)");

  Header header;
  header.data_offset = 8 + header_size;
  const std::string_view text(reinterpret_cast<const char*>(file_bytes.data()) + 8, header_size);
  const Json json = parse_json_strict(text, file_label, "header");
  check(json.is_object(), file_label, ": header is a JSON ", json.type_name(), ", not an object");

  const uint64_t data_size = file_size - header.data_offset;
  for (const auto& [key, value] : json.items()) {
    if (key == kMetadataKey) {
      header.metadata = parse_metadata(value, file_label);
    } else {
      header.tensors.push_back(parse_tensor(key, value, data_size, file_label));
    }
  }
  sort_and_check_overlaps(header.tensors, file_label);
  return header;
}

File::File(fs::path path, std::shared_ptr<const MappedFile> mapping, Header header)
    : path_(std::move(path)), mapping_(std::move(mapping)), header_(std::move(header)) {
  for (size_t i = 0; i < header_.tensors.size(); ++i) index_.emplace(header_.tensors[i].name, i);
}

File File::open(const fs::path& path) {
  auto mapping = std::make_shared<const MappedFile>(path);
  Header header = parse_header(mapping->bytes(), path.string());
  return File(path, std::move(mapping), std::move(header));
}

const TensorInfo* File::find(std::string_view name) const {
  const auto it = index_.find(name);
  return it == index_.end() ? nullptr : &header_.tensors[it->second];
}

const TensorInfo& File::at(std::string_view name) const {
  const TensorInfo* info = find(name);
  if (info == nullptr) fail(path_.string(), ": no tensor named ", quote(name));
  return *info;
}

std::span<const std::byte> File::bytes(const TensorInfo& info) const {
  const uint64_t data_size = mapping_->bytes().size() - header_.data_offset;
  if (info.begin > info.end || info.end > data_size) {
    fail(path_.string(), ": tensor ", quote(info.name), " lies outside this file's data section");
  }
  return {mapping_->bytes().data() + header_.data_offset + info.begin, info.byte_size()};
}

std::shared_ptr<const void> File::keepalive() const { return mapping_; }

Checkpoint::Checkpoint(fs::path path, std::vector<File> files, std::map<std::string, Location, std::less<>> index,
                       std::map<std::string, std::string> metadata)
    : path_(std::move(path)), files_(std::move(files)), index_(std::move(index)), metadata_(std::move(metadata)) {}

Checkpoint Checkpoint::open(const fs::path& path) {
  std::error_code ec;
  if (fs::is_directory(path, ec)) {
    if (fs::exists(path / "model.safetensors", ec)) return open_single(path / "model.safetensors");
    if (fs::exists(path / "model.safetensors.index.json", ec)) {
      return open_index(path / "model.safetensors.index.json");
    }
    fail(path.string(),
         ": directory holds neither model.safetensors nor "
         "model.safetensors.index.json");
  }
  if (path.extension() == ".json") return open_index(path);
  return open_single(path);
}

Checkpoint Checkpoint::open_single(const fs::path& path) {
  std::vector<File> files;
  files.push_back(File::open(path));
  std::map<std::string, Location, std::less<>> index;
  const auto& tensors = files.front().tensors();
  for (size_t i = 0; i < tensors.size(); ++i) index.emplace(tensors[i].name, Location{0, i});
  auto metadata = files.front().metadata();
  return Checkpoint(path, std::move(files), std::move(index), std::move(metadata));
}

Checkpoint Checkpoint::open_index(const fs::path& path) {
  const std::string label = path.string();
  const Json json = parse_json_strict(read_bounded_file(path, max_header_bytes()), label, "index");
  check(json.is_object(), label, ": index is a JSON ", json.type_name(), ", not an object");
  const auto weight_map = json.find("weight_map");
  check(weight_map != json.end() && weight_map->is_object(), label,
        ": index needs a \"weight_map\" object of tensor name -> shard file");

  std::vector<File> files;
  std::map<std::string, size_t> file_of_shard;
  std::map<std::string, Location, std::less<>> index;
  for (const auto& [name, shard] : weight_map->items()) {
    if (!shard.is_string()) {
      fail(label, ": weight_map entry of tensor ", quote(name), " must be a shard file name");
    }
    const auto& shard_name = shard.get_ref<const std::string&>();
    const auto [it, added] = file_of_shard.try_emplace(shard_name, files.size());
    if (added) files.push_back(open_shard(path, shard_name, name));
    const File& file = files[it->second];
    const TensorInfo* info = file.find(name);
    if (info == nullptr) {
      fail(label, ": tensor ", quote(name), " is mapped to shard ", quote(shard_name), ", which has no such tensor");
    }
    index.emplace(name, Location{it->second, static_cast<size_t>(info - file.tensors().data())});
  }
  return Checkpoint(path, std::move(files), std::move(index), parse_index_metadata(json, label));
}

std::vector<std::string> Checkpoint::names() const {
  std::vector<std::string> names;
  names.reserve(index_.size());
  for (const auto& entry : index_) names.push_back(entry.first);
  return names;
}

TensorRef Checkpoint::find(std::string_view name) const {
  const auto it = index_.find(name);
  if (it == index_.end()) return {};
  const File& file = files_[it->second.file];
  return {&file, &file.tensors()[it->second.tensor]};
}

TensorRef Checkpoint::at(std::string_view name) const {
  const TensorRef ref = find(name);
  if (!ref) fail(path_.string(), ": no tensor named ", quote(name));
  return ref;
}

void write(const fs::path& path, const std::vector<TensorView>& tensors,
           const std::map<std::string, std::string>& metadata) {
  const std::string header = encode_header(tensors, metadata, path.string());
  write_file_atomically(path, [&](std::ostream& out) {
    const uint64_t header_size = header.size();
    out.write(reinterpret_cast<const char*>(&header_size), sizeof header_size);
    out.write(header.data(), static_cast<std::streamsize>(header.size()));
    for (const auto& tensor : tensors) {
      out.write(reinterpret_cast<const char*>(tensor.bytes.data()), static_cast<std::streamsize>(tensor.bytes.size()));
    }
  });
}

}  // namespace fibertune::safetensors
