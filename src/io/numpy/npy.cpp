#include "io/numpy/npy.h"

#include <algorithm>
#include <cstring>
#include <string_view>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/mapped_file.h"
#include "io/numpy/header_literal.h"

namespace fibertune::numpy {

namespace {

// ref: numpy.lib.format — MAGIC_PREFIX, ARRAY_ALIGN and GROWTH_AXIS_MAX_DIGITS.
constexpr std::string_view kMagic = "\x93NUMPY";
constexpr size_t kArrayAlign = 64;
constexpr size_t kGrowthAxisMaxDigits = 21;
constexpr size_t kMaxVersion1HeaderLength = 65535;
// ref: numpy.lib.format._MAX_HEADER_SIZE — np.load refuses longer headers unless told otherwise,
// since evaluating a large literal is unsafe. A header holds three short fields and the shape,
// so it never needs more than this plus room for npy_max_dims dimensions, each at most
// "-9223372036854775808L, ".
constexpr uint64_t kNumPyMaxHeaderSize = 10000;
constexpr uint64_t kMaxBytesPerDim = 23;

uint64_t read_le(std::span<const std::byte> bytes, size_t offset, size_t width) {
  uint64_t value = 0;
  for (size_t i = 0; i < width; ++i) {
    value |= static_cast<uint64_t>(bytes[offset + i]) << (8 * i);
  }
  return value;
}

const Literal& header_field(const Literal& dict, std::string_view key, Literal::Kind kind, std::string_view kind_name,
                            const std::string& label) {
  for (const auto& [name, value] : dict.entries) {
    if (name != key) continue;
    check(value.kind == kind, label, ": header field '", key, "' must be ", kind_name);
    return value;
  }
  fail(label, ": header has no '", key, "' field");
}

// Copies element i of a Fortran-order buffer to position i of C order.
std::vector<std::byte> fortran_to_c(std::span<const std::byte> data, const std::vector<int64_t>& shape,
                                    size_t itemsize) {
  std::vector<std::byte> out(data.size());
  std::byte* next = out.data();
  for_each_fortran_index(shape, [&](int64_t source) {
    std::memcpy(next, data.data() + static_cast<size_t>(source) * itemsize, itemsize);
    next += itemsize;
  });
  return out;
}

// The longest header a valid file of at most npy_max_dims dimensions can have. Bounding it
// before parsing keeps a hostile header from making the literal parser allocate tens of times
// its length or spend quadratic time on duplicate keys.
uint64_t max_header_length() {
  const uint64_t dims = limits().npy_max_dims;
  if (dims > (UINT64_MAX - kNumPyMaxHeaderSize) / kMaxBytesPerDim) return UINT64_MAX;
  return kNumPyMaxHeaderSize + kMaxBytesPerDim * dims;
}

}  // namespace

NpyHeader parse_npy_header(std::span<const std::byte> bytes, const std::string& label) {
  check(bytes.size() >= kMagic.size() + 2, label, ": truncated .npy file (", bytes.size(), " bytes)");
  check(std::memcmp(bytes.data(), kMagic.data(), kMagic.size()) == 0, label, ": not a .npy file (bad magic)");
  NpyHeader header;
  header.major_version = static_cast<int>(bytes[6]);
  header.minor_version = static_cast<int>(bytes[7]);
  check((header.major_version >= 1 && header.major_version <= 3) && header.minor_version == 0, label,
        ": unsupported .npy version ", header.major_version, ".", header.minor_version, " (supported: 1.0, 2.0, 3.0)");
  const size_t length_width = header.major_version == 1 ? 2 : 4;
  const size_t prefix = kMagic.size() + 2 + length_width;
  check(bytes.size() >= prefix, label, ": truncated .npy header");
  const uint64_t header_length = read_le(bytes, kMagic.size() + 2, length_width);
  check(header_length <= bytes.size() - prefix, label, ": header length ", header_length,
        " runs past the end of the file (", bytes.size(), " bytes)");
  check(header_length <= max_header_length(), label, ": header of ", header_length, " bytes is longer than the ",
        max_header_length(), " that a shape of at most ", limits().npy_max_dims, " dimensions needs",
        limit_hint("npy_max_dims"));
  header.data_offset = prefix + header_length;

  const std::string_view text(reinterpret_cast<const char*>(bytes.data()) + prefix, static_cast<size_t>(header_length));
  const Literal dict = parse_literal(text, label);
  check(dict.kind == Literal::Kind::kDict, label, ": header is not a dict");
  for (const auto& entry : dict.entries) {
    check(entry.key == "descr" || entry.key == "fortran_order" || entry.key == "shape", label,
          ": unexpected header field '", entry.key, "'");
  }
  header.descr = header_field(dict, "descr", Literal::Kind::kString, "a string", label).text;
  header.fortran_order = header_field(dict, "fortran_order", Literal::Kind::kBoolean, "True or False", label).boolean;
  const Literal& shape = header_field(dict, "shape", Literal::Kind::kTuple, "a tuple of integers", label);
  check_ndim(shape.items.size(), label);
  for (const Literal& dim : shape.items) {
    check(dim.kind == Literal::Kind::kInteger, label, ": header field 'shape' must be a tuple of integers");
    header.shape.push_back(dim.integer);
  }
  header.is_object = header.descr == "|O";
  if (!header.is_object) header.dtype = parse_descr(header.descr, label);
  checked_numel(header.shape, header.is_object ? 1 : dtype_size(header.dtype.dtype), label);
  return header;
}

Array decode_array_data(const ParsedDescr& dtype, std::vector<int64_t> shape, bool fortran_order,
                        std::span<const std::byte> data, const std::string& context, DecodeBudget& budget) {
  const size_t itemsize = dtype_size(dtype.dtype);
  const int64_t numel = checked_numel(shape, itemsize, context);
  const uint64_t expected = static_cast<uint64_t>(numel) * itemsize;
  check(data.size() == expected, context, ": shape ", shape_string(shape), " of ", dtype_descr(dtype.dtype), " needs ",
        expected, " bytes of data, found ", data.size());
  budget.take(expected, "array data of shape " + shape_string(shape));
  std::vector<std::byte> bytes = fortran_order && shape.size() > 1 ? fortran_to_c(data, shape, itemsize)
                                                                   : std::vector<std::byte>(data.begin(), data.end());
  if (dtype.big_endian) {
    for (size_t offset = 0; offset < bytes.size(); offset += itemsize) {
      std::reverse(bytes.begin() + static_cast<ptrdiff_t>(offset),
                   bytes.begin() + static_cast<ptrdiff_t>(offset + itemsize));
    }
  }
  if (dtype.dtype == DType::kBool) {
    for (std::byte& b : bytes) b = b == std::byte{0} ? std::byte{0} : std::byte{1};
  }
  return Array(dtype.dtype, std::move(shape), std::move(bytes));
}

Array decode_npy(std::span<const std::byte> bytes, const std::string& label) {
  NpyHeader header = parse_npy_header(bytes, label);
  check(!header.is_object, label, ": object array (pickled data); read it with numpy::read_object_npy");
  DecodeBudget budget(label, bytes.size());
  return decode_array_data(header.dtype, std::move(header.shape), header.fortran_order,
                           bytes.subspan(header.data_offset), label, budget);
}

Array read_npy(const std::filesystem::path& path) {
  const MappedFile file(path);
  return decode_npy(file.bytes(), path.string());
}

std::vector<std::byte> encode_npy(const Array& array) {
  // ref: numpy.lib.format._write_array_header — keys sorted, repr() values, then spaces so the
  // first axis can grow in place, then _wrap_header's alignment padding and newline.
  std::string dict = "{'descr': '" + std::string(dtype_descr(array.dtype())) +
                     "', 'fortran_order': False, 'shape': " + array.shape_string() + ", }";
  if (array.ndim() > 0) {
    dict.append(kGrowthAxisMaxDigits - std::to_string(array.shape()[0]).size(), ' ');
  }
  const size_t length = dict.size() + 1;  // + the final newline
  int major = 1;
  size_t prefix = kMagic.size() + 2 + 2;
  size_t padding = kArrayAlign - (prefix + length) % kArrayAlign;
  if (length + padding > kMaxVersion1HeaderLength) {
    major = 2;
    prefix = kMagic.size() + 2 + 4;
    padding = kArrayAlign - (prefix + length) % kArrayAlign;
  }
  const size_t header_length = length + padding;

  std::vector<std::byte> out;
  out.reserve(prefix + header_length + array.bytes().size());
  const auto append = [&out](std::string_view text) {
    for (char c : text) out.push_back(static_cast<std::byte>(c));
  };
  append(kMagic);
  out.push_back(static_cast<std::byte>(major));
  out.push_back(std::byte{0});
  for (size_t i = 0; i < prefix - kMagic.size() - 2; ++i) {
    out.push_back(static_cast<std::byte>((header_length >> (8 * i)) & 0xff));
  }
  append(dict);
  out.insert(out.end(), padding, std::byte{' '});
  out.push_back(std::byte{'\n'});
  out.insert(out.end(), array.bytes().begin(), array.bytes().end());
  return out;
}

void write_npy(const std::filesystem::path& path, const Array& array) {
  const std::vector<std::byte> bytes = encode_npy(array);
  write_file_atomically(path, std::string_view(reinterpret_cast<const char*>(bytes.data()), bytes.size()));
}

}  // namespace fibertune::numpy
