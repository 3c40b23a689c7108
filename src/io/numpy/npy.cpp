#include "io/numpy/npy.h"

#include <algorithm>
#include <cstring>
#include <string_view>

#include "core/atomic_file.h"
#include "core/error.h"
#include "io/numpy/header_literal.h"
#include "core/mapped_file.h"

namespace fibertune::numpy {

namespace {

// ref: numpy.lib.format — MAGIC_PREFIX, ARRAY_ALIGN and GROWTH_AXIS_MAX_DIGITS.
constexpr std::string_view kMagic = "\x93NUMPY";
constexpr size_t kArrayAlign = 64;
constexpr size_t kGrowthAxisMaxDigits = 21;
constexpr size_t kMaxVersion1HeaderLength = 65535;

uint64_t read_le(std::span<const std::byte> bytes, size_t offset, size_t width) {
  uint64_t value = 0;
  for (size_t i = 0; i < width; ++i) {
    value |= static_cast<uint64_t>(bytes[offset + i]) << (8 * i);
  }
  return value;
}

const Literal& header_field(const Literal& dict, std::string_view key, Literal::Kind kind,
                            std::string_view kind_name, const std::string& label) {
  for (const auto& [name, value] : dict.entries) {
    if (name != key) continue;
    check(value.kind == kind, label, ": header field '", key, "' must be ", kind_name);
    return value;
  }
  fail(label, ": header has no '", key, "' field");
}

// Copies element i of a Fortran-order buffer to position i of C order: walks the C-order
// multi-index like an odometer while tracking the matching Fortran offset.
std::vector<std::byte> fortran_to_c(std::span<const std::byte> data,
                                    const std::vector<int64_t>& shape, size_t itemsize) {
  std::vector<std::byte> out(data.size());
  const size_t ndim = shape.size();
  std::vector<int64_t> stride(ndim);  // Fortran strides in elements
  int64_t step = 1;
  for (size_t k = 0; k < ndim; ++k) {
    stride[k] = step;
    step *= shape[k];
  }
  std::vector<int64_t> index(ndim, 0);
  int64_t source = 0;
  const size_t count = data.size() / itemsize;
  for (size_t i = 0; i < count; ++i) {
    std::memcpy(out.data() + i * itemsize, data.data() + source * itemsize, itemsize);
    for (size_t k = ndim; k-- > 0;) {
      source += stride[k];
      if (++index[k] < shape[k]) break;
      source -= stride[k] * shape[k];
      index[k] = 0;
    }
  }
  return out;
}

}  // namespace

NpyHeader parse_npy_header(std::span<const std::byte> bytes, const std::string& label) {
  check(bytes.size() >= kMagic.size() + 2, label, ": truncated .npy file (", bytes.size(),
        " bytes)");
  check(std::memcmp(bytes.data(), kMagic.data(), kMagic.size()) == 0, label,
        ": not a .npy file (bad magic)");
  NpyHeader header;
  header.major_version = static_cast<int>(bytes[6]);
  header.minor_version = static_cast<int>(bytes[7]);
  check((header.major_version >= 1 && header.major_version <= 3) && header.minor_version == 0,
        label, ": unsupported .npy version ", header.major_version, ".", header.minor_version,
        " (supported: 1.0, 2.0, 3.0)");
  const size_t length_width = header.major_version == 1 ? 2 : 4;
  const size_t prefix = kMagic.size() + 2 + length_width;
  check(bytes.size() >= prefix, label, ": truncated .npy header");
  const uint64_t header_length = read_le(bytes, kMagic.size() + 2, length_width);
  check(header_length <= bytes.size() - prefix, label, ": header length ", header_length,
        " runs past the end of the file (", bytes.size(), " bytes)");
  header.data_offset = prefix + header_length;

  const std::string_view text(reinterpret_cast<const char*>(bytes.data()) + prefix,
                              static_cast<size_t>(header_length));
  const Literal dict = parse_literal(text, label);
  check(dict.kind == Literal::Kind::Dict, label, ": header is not a dict");
  for (const auto& entry : dict.entries) {
    check(entry.key == "descr" || entry.key == "fortran_order" || entry.key == "shape", label,
          ": unexpected header field '", entry.key, "'");
  }
  header.descr = header_field(dict, "descr", Literal::Kind::String, "a string", label).text;
  header.fortran_order =
      header_field(dict, "fortran_order", Literal::Kind::Boolean, "True or False", label).boolean;
  const Literal& shape =
      header_field(dict, "shape", Literal::Kind::Tuple, "a tuple of integers", label);
  for (const Literal& dim : shape.items) {
    check(dim.kind == Literal::Kind::Integer, label, ": header field 'shape' must be a tuple of integers");
    header.shape.push_back(dim.integer);
  }
  header.is_object = header.descr == "|O";
  if (!header.is_object) header.dtype = parse_descr(header.descr, label);
  checked_numel(header.shape, header.is_object ? 1 : dtype_size(header.dtype.dtype), label);
  return header;
}

Array decode_array_data(const ParsedDescr& dtype, std::vector<int64_t> shape, bool fortran_order,
                        std::span<const std::byte> data, const std::string& context) {
  const size_t itemsize = dtype_size(dtype.dtype);
  const int64_t numel = checked_numel(shape, itemsize, context);
  const uint64_t expected = static_cast<uint64_t>(numel) * itemsize;
  check(data.size() == expected, context, ": shape ", shape_string(shape), " of ",
        dtype_descr(dtype.dtype), " needs ", expected, " bytes of data, found ", data.size());
  std::vector<std::byte> bytes = fortran_order && shape.size() > 1
                                     ? fortran_to_c(data, shape, itemsize)
                                     : std::vector<std::byte>(data.begin(), data.end());
  if (dtype.big_endian) {
    for (size_t offset = 0; offset < bytes.size(); offset += itemsize) {
      std::reverse(bytes.begin() + static_cast<ptrdiff_t>(offset),
                   bytes.begin() + static_cast<ptrdiff_t>(offset + itemsize));
    }
  }
  if (dtype.dtype == DType::Bool) {
    for (std::byte& b : bytes) b = b == std::byte{0} ? std::byte{0} : std::byte{1};
  }
  return Array(dtype.dtype, std::move(shape), std::move(bytes));
}

Array decode_npy(std::span<const std::byte> bytes, const std::string& label) {
  NpyHeader header = parse_npy_header(bytes, label);
  check(!header.is_object, label,
        ": object array (pickled data); read it with numpy::read_object_npy");
  return decode_array_data(header.dtype, std::move(header.shape), header.fortran_order,
                           bytes.subspan(header.data_offset), label);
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
  write_file_atomically(path, std::string_view(reinterpret_cast<const char*>(bytes.data()),
                                               bytes.size()));
}

}  // namespace fibertune::numpy
