// The .npy format: one array, a self-describing header, then the raw elements.
//
// ref: numpy.lib.format (NEP 1) — the magic "\x93NUMPY", a major and minor version byte, the
// header length (2 bytes little-endian for version 1.0, 4 bytes for 2.0 and 3.0), the header
// (a Python dict literal with 'descr', 'fortran_order' and 'shape', latin-1 for 1.0/2.0 and
// UTF-8 for 3.0, padded with spaces and a newline so the data starts 64-byte aligned), then
// numel * itemsize bytes in C or Fortran order. Object arrays ('|O') hold a pickle instead;
// read those with pickle.h.
//
// Every error is a fibertune::Error whose one-line message starts with the file label.
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <span>
#include <string>
#include <vector>

#include "core/limits.h"
#include "io/numpy/array.h"
#include "io/numpy/dtype.h"

namespace fibertune::numpy {

struct NpyHeader {
  int major_version = 1;
  int minor_version = 0;
  std::string descr;       // as written, e.g. ">f8" or "|O"
  bool is_object = false;  // descr "|O": the payload is a pickle, `dtype` is meaningless
  ParsedDescr dtype;
  bool fortran_order = false;
  std::vector<int64_t> shape;
  uint64_t data_offset = 0;  // where the payload starts
};

// Parses and validates the header at the start of `bytes` (a whole file). Errors: truncated
// file, bad magic, unsupported version, a header longer than a shape of npy_max_dims dimensions
// needs, malformed literal, missing/extra/mistyped keys, unknown dtype, more dimensions than
// limits().npy_max_dims, negative or overflowing shape.
NpyHeader parse_npy_header(std::span<const std::byte> bytes, const std::string& label);

// Converts raw element bytes to an Array: swaps big-endian bytes, transposes Fortran order to
// C order (in time linear in the element count), and stores bools as 0/1. Throws
// "CONTEXT: ..." unless `data` holds exactly numel * itemsize bytes; the array's bytes are
// taken from `budget` (the file's) before they are allocated.
Array decode_array_data(const ParsedDescr& dtype, std::vector<int64_t> shape, bool fortran_order,
                        std::span<const std::byte> data, const std::string& context, DecodeBudget& budget);

// Decodes a whole .npy file held in memory, within a decode budget of its own. An object array
// is an error that points to pickle.h's readers.
Array decode_npy(std::span<const std::byte> bytes, const std::string& label);

// Reads a .npy file (label: the path).
Array read_npy(const std::filesystem::path& path);

// The .npy bytes NumPy's np.save would write for `array`: version 1.0 (2.0 when the header
// exceeds 65535 bytes), C order, little-endian, data 64-byte aligned.
std::vector<std::byte> encode_npy(const Array& array);

// Writes encode_npy(array) to `path` atomically (see core/atomic_file.h).
void write_npy(const std::filesystem::path& path, const Array& array);

}  // namespace fibertune::numpy
