// The safetensors format, read through a memory map and written atomically.
//
// A file is an 8-byte little-endian header length N, N bytes of JSON mapping each tensor name
// to {"dtype", "shape", "data_offsets": [begin, end]} (plus an optional "__metadata__" object
// of string -> string), then the data section that the offsets index into. Everything here is
// torch-free; src/nn/tensor_file.h bridges to torch::Tensor. Offsets are 64-bit throughout, so
// files over 4 GiB work. The host must be little-endian (checked at compile time).
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <map>
#include <memory>
#include <span>
#include <string>
#include <string_view>
#include <vector>

namespace fibertune::safetensors {

enum class DType { kF64, kF32, kF16, kBF16, kI64, kI32, kI16, kI8, kU8, kBool };

// Bytes per element.
size_t dtype_size(DType dtype);
// The name the format uses ("F64", "BF16", "BOOL", ...).
std::string_view dtype_name(DType dtype);
// The inverse of dtype_name; throws fibertune::Error starting with `context` if unknown.
DType parse_dtype(std::string_view name, const std::string& context);

struct TensorInfo {
  std::string name;
  DType dtype = DType::kF32;
  std::vector<int64_t> shape;
  uint64_t begin = 0;  // byte offsets into the data section, [begin, end)
  uint64_t end = 0;

  int64_t numel() const;
  uint64_t byte_size() const { return end - begin; }
};

struct Header {
  std::vector<TensorInfo> tensors;  // in data-section order (by begin offset, then name)
  std::map<std::string, std::string> metadata;
  uint64_t data_offset = 0;  // where the data section starts in the file: 8 + header length
};

// Parses and validates the header of a whole file held in `file_bytes` (only the header is
// read; the data section is only bounds-checked against). Every problem is a fibertune::Error
// whose one-line message starts with `file_label` and names the offending tensor or field.
Header parse_header(std::span<const std::byte> file_bytes, const std::string& file_label);

}  // namespace fibertune::safetensors

namespace fibertune {
class MappedFile;
}  // namespace fibertune

namespace fibertune::safetensors {

// A safetensors file mapped read-only into memory. Opening parses only the header; tensor bytes
// are paged in by the kernel when a caller first reads them. The mapping lives as long as the
// File or any keepalive() handle. Truncating the file while it is mapped is undefined (SIGBUS).
class File {
 public:
  static File open(const std::filesystem::path& path);

  const std::filesystem::path& path() const { return path_; }
  const std::vector<TensorInfo>& tensors() const { return header_.tensors; }
  const std::map<std::string, std::string>& metadata() const { return header_.metadata; }
  uint64_t data_offset() const { return header_.data_offset; }

  // nullptr if there is no such tensor.
  const TensorInfo* find(std::string_view name) const;
  // Throws "FILE: no tensor named 'X'".
  const TensorInfo& at(std::string_view name) const;
  // The tensor's bytes inside the mapping (no copy). `info` must come from this file.
  std::span<const std::byte> bytes(const TensorInfo& info) const;
  // Shares ownership of the mapping, for views that outlive this File.
  std::shared_ptr<const void> keepalive() const;

 private:
  File(std::filesystem::path path, std::shared_ptr<const MappedFile> mapping, Header header);

  std::filesystem::path path_;
  std::shared_ptr<const MappedFile> mapping_;
  Header header_;
  std::map<std::string, size_t, std::less<>> index_;  // name -> position in header_.tensors
};

// Where a checkpoint tensor lives; both null when it was not found.
struct TensorRef {
  const File* file = nullptr;
  const TensorInfo* info = nullptr;

  explicit operator bool() const { return info != nullptr; }
};

// A checkpoint made of one safetensors file or of shards listed by a
// model.safetensors.index.json ({"metadata": {...}, "weight_map": {"name": "shard", ...}}).
class Checkpoint {
 public:
  // Accepts a .safetensors file, an index .json file, or a directory holding model.safetensors
  // or else model.safetensors.index.json. Every shard is opened (headers only) and every mapped
  // tensor is checked to be in its shard.
  static Checkpoint open(const std::filesystem::path& path);

  // The file or index that was opened.
  const std::filesystem::path& path() const { return path_; }
  const std::vector<File>& files() const { return files_; }
  // The single file's __metadata__, or the index's "metadata" (non-string values as JSON text).
  const std::map<std::string, std::string>& metadata() const { return metadata_; }
  // All tensor names, sorted.
  std::vector<std::string> names() const;
  TensorRef find(std::string_view name) const;
  // Throws "CHECKPOINT: no tensor named 'X'".
  TensorRef at(std::string_view name) const;

 private:
  struct Location {
    size_t file;
    size_t tensor;
  };

  Checkpoint(std::filesystem::path path, std::vector<File> files, std::map<std::string, Location, std::less<>> index,
             std::map<std::string, std::string> metadata);
  static Checkpoint open_single(const std::filesystem::path& path);
  static Checkpoint open_index(const std::filesystem::path& path);

  std::filesystem::path path_;
  std::vector<File> files_;
  std::map<std::string, Location, std::less<>> index_;
  std::map<std::string, std::string> metadata_;
};

// One tensor to write: `bytes` holds numel * dtype_size bytes in row-major order.
struct TensorView {
  std::string name;
  DType dtype = DType::kF32;
  std::vector<int64_t> shape;
  std::span<const std::byte> bytes;
};

// Writes `tensors` (laid out in the order given) and `metadata` to `path` atomically. The header
// is padded with spaces so the data section starts at a multiple of 8 bytes. Shapes, byte sizes
// and names are all validated before anything is written.
void write(const std::filesystem::path& path, const std::vector<TensorView>& tensors,
           const std::map<std::string, std::string>& metadata = {});

}  // namespace fibertune::safetensors
