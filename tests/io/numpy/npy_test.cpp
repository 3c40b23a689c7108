#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>

#include "core/limits.h"
#include "io/numpy/header_literal.h"
#include "io/numpy/npy.h"
#include "numpy_test_support.h"
#include "support/test_support.h"

namespace fibertune::numpy {
namespace {

using testing::expect_error;
using testing::fixture;
using testing::fixture_value;
using testing::to_bytes;

constexpr DType kAllDTypes[] = {DType::kBool,   DType::kInt8,    DType::kInt16,   DType::kInt32,
                                DType::kInt64,  DType::kUInt8,   DType::kUInt16,  DType::kUInt32,
                                DType::kUInt64, DType::kFloat16, DType::kFloat32, DType::kFloat64};

// The fixture name part of each dtype: "b1", "i2", ...
std::string short_name(DType dtype) { return std::string(dtype_descr(dtype).substr(1)); }

// An array of `shape` whose bytes count up from 1, so every element differs.
Array patterned(DType dtype, std::vector<int64_t> shape) {
  Array array(dtype, std::move(shape));
  auto bytes = array.mutable_bytes();
  for (size_t i = 0; i < bytes.size(); ++i) {
    bytes[i] = dtype == DType::kBool ? std::byte(i % 2) : std::byte((i + 1) & 0xff);
  }
  return array;
}

// A .npy file with the given header text and payload, version 1.0.
std::string npy_with_header(std::string_view header, std::string_view payload = {}) {
  std::string out = "\x93NUMPY\x01";
  out += '\0';
  const auto length = static_cast<uint16_t>(header.size());
  out += static_cast<char>(length & 0xff);
  out += static_cast<char>(length >> 8);
  return out.append(header).append(payload);
}

Array decode(std::string_view bytes) {
  const auto data = to_bytes(bytes);
  return decode_npy(data, "test.npy");
}

class NpyTest : public fibertune::testing::TempDirTest {};

TEST_F(NpyTest, RoundTripsEveryDTypeAndShape) {
  const std::vector<std::vector<int64_t>> shapes = {{}, {0}, {5}, {2, 3}, {3, 0, 2}, {2, 1, 3, 2}};
  for (DType dtype : kAllDTypes) {
    for (const auto& shape : shapes) {
      const Array array = patterned(dtype, shape);
      const auto path = dir_ / "array.npy";
      write_npy(path, array);
      EXPECT_EQ(read_npy(path), array) << dtype_descr(dtype) << " " << array.shape_string();
    }
  }
}

TEST_F(NpyTest, HeaderIsAlignedLikeNumPy) {
  const auto bytes = encode_npy(patterned(DType::kFloat32, {3, 4}));
  const NpyHeader header = parse_npy_header(bytes, "x");
  EXPECT_EQ(header.major_version, 1);
  EXPECT_EQ(header.data_offset % 64, 0u);
  EXPECT_EQ(static_cast<char>(bytes[header.data_offset - 1]), '\n');
}

TEST_F(NpyTest, WritesVersion2WhenTheHeaderNeedsIt) {
  // 30000 dimensions of size 1 make a header over 65535 bytes; reading it back needs the limit
  // on dimensions (NumPy's 64 by default) raised.
  ScopedLimits dims;
  dims->npy_max_dims = 30000;
  const Array array = patterned(DType::kInt16, std::vector<int64_t>(30000, 1));
  const auto bytes = encode_npy(array);
  const NpyHeader header = parse_npy_header(bytes, "x");
  EXPECT_EQ(header.major_version, 2);
  EXPECT_EQ(header.data_offset % 64, 0u);
  EXPECT_EQ(decode_npy(bytes, "x"), array);
}

TEST_F(NpyTest, ReadsEveryDTypeWrittenByNumPy) {
  for (DType dtype : kAllDTypes) {
    const auto path = fixture("dtype_" + short_name(dtype) + ".npy");
    const Array array = read_npy(path);
    EXPECT_EQ(array.dtype(), dtype) << path;
    EXPECT_EQ(array.shape(), (std::vector<int64_t>{2, 3}));
    const auto values = array.to_doubles();
    for (int i = 0; i < 6; ++i) EXPECT_EQ(values[i], fixture_value(dtype, i)) << path << " " << i;
    // Our writer produces NumPy's exact bytes.
    EXPECT_EQ(fibertune::testing::read_bytes(path), testing::to_string(encode_npy(array))) << path;
  }
}

TEST_F(NpyTest, ReadsTypedValues) {
  EXPECT_EQ(read_npy(fixture("dtype_i4.npy")).values<int32_t>()[5], 3);
  EXPECT_EQ(read_npy(fixture("dtype_u8.npy")).values<uint64_t>()[2], 80u);
  EXPECT_EQ(read_npy(fixture("dtype_b1.npy")).values<bool>()[1], false);
  EXPECT_EQ(read_npy(fixture("dtype_f4.npy")).values<float>()[0], -1.0f);
  expect_error([] { read_npy(fixture("dtype_f4.npy")).values<double>(); }, {"array is <f4, not <f8"});
  expect_error([] { read_npy(fixture("dtype_f4.npy")).item<float>(); }, {"(2, 3)", "item()"});
}

TEST_F(NpyTest, SwapsBigEndian) {
  for (DType dtype : kAllDTypes) {
    if (dtype_size(dtype) == 1) continue;
    const auto path = fixture("big_endian_" + short_name(dtype) + ".npy");
    const Array array = read_npy(path);
    EXPECT_EQ(array.dtype(), dtype) << path;
    const auto values = array.to_doubles();
    for (int i = 0; i < 6; ++i) EXPECT_EQ(values[i], fixture_value(dtype, i)) << path << " " << i;
  }
}

TEST_F(NpyTest, TransposesFortranOrder) {
  const Array array = read_npy(fixture("fortran_f4.npy"));
  EXPECT_EQ(array.shape(), (std::vector<int64_t>{2, 3, 4}));
  const auto values = array.values<float>();
  for (int i = 0; i < 24; ++i) EXPECT_EQ(values[i], static_cast<float>(i)) << i;
}

TEST_F(NpyTest, ReadsVersions2And3ZeroDAndEmpty) {
  const Array v2 = read_npy(fixture("version2_i2.npy"));
  EXPECT_EQ(v2.shape(), (std::vector<int64_t>{5}));
  EXPECT_EQ(v2.values<int16_t>()[4], 4);
  const Array v3 = read_npy(fixture("version3_u1.npy"));
  EXPECT_EQ(v3.values<uint8_t>()[3], 3);
  const Array scalar = read_npy(fixture("scalar_f8.npy"));
  EXPECT_EQ(scalar.ndim(), 0u);
  EXPECT_EQ(scalar.item<double>(), 3.25);
  const Array empty = read_npy(fixture("empty_f4.npy"));
  EXPECT_EQ(empty.shape(), (std::vector<int64_t>{0, 3}));
  EXPECT_EQ(empty.numel(), 0);
}

TEST_F(NpyTest, ReadsEpisodeBoundaries) {
  const Array ids = read_npy(fixture("ep_start_end_ids.npy"));
  EXPECT_EQ(ids.shape(), (std::vector<int64_t>{3, 2}));
  const std::vector<int64_t> expected = {0, 64, 65, 128, 129, 200};
  const auto values = ids.values<int64_t>();
  EXPECT_EQ(std::vector<int64_t>(values.begin(), values.end()), expected);
}

TEST_F(NpyTest, ConvertsHalfPrecision) {
  EXPECT_EQ(half_to_float(0x3c00), 1.0f);
  EXPECT_EQ(half_to_float(0xc000), -2.0f);
  EXPECT_EQ(half_to_float(0x0001), std::ldexp(1.0f, -24));  // smallest subnormal
  EXPECT_EQ(half_to_float(0x7c00), std::numeric_limits<float>::infinity());
  EXPECT_TRUE(std::isnan(half_to_float(0x7e00)));
}

TEST_F(NpyTest, ParsesHeaderLiterals) {
  const Literal dict = parse_literal("{'a': (1, -2L,), \"b\": True, 'c': ()}", "x");
  ASSERT_EQ(dict.entries.size(), 3u);
  EXPECT_EQ(dict.entries[0].value.items[1].integer, -2);
  EXPECT_TRUE(dict.entries[1].value.boolean);
  EXPECT_TRUE(dict.entries[2].value.items.empty());
  EXPECT_EQ(parse_literal("(7,)", "x").items.size(), 1u);
  EXPECT_EQ(parse_literal("-9223372036854775808", "x").integer, std::numeric_limits<int64_t>::min());
  for (const char* bad :
       {"(7)", "{'a' 1}", "{'a': 1,,}", "{1: 2}", "'abc", "'a\\n'", "[1]", "None", "9223372036854775808", "{'a': 1} x",
        "((((((((((1,),),),),),),),),),)", "{'a': 1, 'a': 2}", ""}) {
    expect_error([bad] { parse_literal(bad, "x.npy"); }, {"x.npy: malformed header literal"});
  }
}

TEST_F(NpyTest, RejectsBadFiles) {
  const std::string good = "{'descr': '<f4', 'fortran_order': False, 'shape': (2,), }";
  const std::string payload(8, '\0');
  EXPECT_EQ(decode(npy_with_header(good, payload)).numel(), 2);

  expect_error([] { decode("\x93NUM"); }, {"test.npy", "truncated"});
  expect_error([&] { decode("\x93NUMPX\x01" + std::string(1, '\0') + "\0\0"); }, {"bad magic"});
  expect_error(
      [&] {
        std::string bytes = npy_with_header(good, payload);
        bytes[6] = 4;
        decode(bytes);
      },
      {"unsupported .npy version 4.0"});
  expect_error([&] { decode(npy_with_header(good).substr(0, 20)); }, {"runs past the end"});
  expect_error([&] { decode(npy_with_header(good, payload.substr(1))); },
               {"test.npy", "shape (2,) of <f4 needs 8 bytes of data, found 7"});
  expect_error([&] { decode(npy_with_header(good, payload + "x")); }, {"found 9"});
  expect_error([&] { decode(npy_with_header("{'descr': '<c8', 'fortran_order': False, 'shape': (2,), }")); },
               {"unsupported dtype '<c8'"});
  expect_error([&] { decode(npy_with_header("{'descr': '<f4', 'shape': (2,), }")); }, {"no 'fortran_order' field"});
  expect_error([&] { decode(npy_with_header("{'descr': '<f4', 'fortran_order': 0, 'shape': (2,), }")); },
               {"'fortran_order' must be True or False"});
  expect_error([&] { decode(npy_with_header("{'descr': '<f4', 'fortran_order': False, 'shape': (2,), 'x': 1}")); },
               {"unexpected header field 'x'"});
  expect_error([&] { decode(npy_with_header("{'descr': '<f4', 'fortran_order': False, 'shape': (-1,), }")); },
               {"negative dimension"});
  expect_error(
      [&] { decode(npy_with_header("{'descr': '<f8', 'fortran_order': False, 'shape': (4294967296, 4294967296), }")); },
      {"fit in 64 bits"});
  expect_error([&] { decode(npy_with_header("{'descr': '<f4', 'fortran_order': False, 'shape': [2], }")); },
               {"malformed header literal"});
  expect_error([&] { decode(npy_with_header("{'descr': '|O', 'fortran_order': False, 'shape': (), }")); },
               {"object array", "read_object_npy"});
  expect_error([&] { read_npy(dir_ / "missing.npy"); }, {"missing.npy: cannot open"});
}

// A header for `shape`, spelled as NumPy does.
std::string header_for(const std::vector<int64_t>& shape, bool fortran_order, std::string_view descr) {
  return "{'descr': '" + std::string(descr) + "', 'fortran_order': " + (fortran_order ? "True" : "False") +
         ", 'shape': " + shape_string(shape) + ", }";
}

TEST_F(NpyTest, TransposesFortranOrderAroundSizeOneDimensions) {
  // 64 dimensions, most of size 1: the walk skips those, and must still put every element
  // where NumPy would. Element f of the file holds f, its Fortran-order index.
  std::vector<int64_t> shape(64, 1);
  shape[0] = 2;
  shape[20] = 3;
  shape[40] = 4;
  shape[63] = 5;
  std::string payload;
  for (int32_t f = 0; f < 120; ++f) payload.append(reinterpret_cast<const char*>(&f), 4);
  const Array array = decode(npy_with_header(header_for(shape, true, "<i4"), payload));
  ASSERT_EQ(array.shape(), shape);
  const auto values = array.values<int32_t>();
  for (int64_t c = 0; c < 120; ++c) {
    // The C-order multi-index of c, then its Fortran-order offset, the slow way.
    int64_t rest = c;
    int64_t f = 0;
    std::vector<int64_t> index(shape.size());
    for (size_t k = shape.size(); k-- > 0;) {
      index[k] = rest % shape[k];
      rest /= shape[k];
    }
    for (size_t k = 0, stride = 1; k < shape.size(); stride *= static_cast<size_t>(shape[k]), ++k) {
      f += index[k] * static_cast<int64_t>(stride);
    }
    ASSERT_EQ(values[static_cast<size_t>(c)], f) << c;
  }
}

TEST_F(NpyTest, RefusesMoreDimensionsThanNpyMaxDims) {
  EXPECT_EQ(decode(npy_with_header(header_for(std::vector<int64_t>(64, 1), true, "<f4"), std::string(4, '\0'))).ndim(),
            64u);
  const std::string too_many = header_for(std::vector<int64_t>(65, 1), true, "<f4");
  expect_error([&] { decode(npy_with_header(too_many)); },
               {"test.npy: shape has 65 dimensions, more than 64",
                "(the npy_max_dims limit; raise it with --limit npy_max_dims=N)"});
  {
    ScopedLimits dims;
    dims->npy_max_dims = 3;
    expect_error(
        [] {
          decode(npy_with_header(header_for({2, 2, 2, 2}, false, "<f4")));
        },
        {"test.npy: shape has 4 dimensions, more than 3", "npy_max_dims"});
  }
  EXPECT_EQ(limits().npy_max_dims, 64u);
  // Padding does not make room for a longer literal: a header is refused before it is parsed
  // once it is longer than any shape of npy_max_dims dimensions needs.
  const std::string padded = header_for({2}, false, "<f4") + std::string(20000, ' ');
  expect_error([&] { decode(npy_with_header(padded, std::string(8, '\0'))); },
               {"test.npy: header of " + std::to_string(padded.size()) +
                " bytes is longer than the 11472 that a shape of at most 64 dimensions needs "
                "(the npy_max_dims limit; raise it with --limit npy_max_dims=N)"});
}

TEST_F(NpyTest, WritesAtomically) {
  const auto path = dir_ / "a.npy";
  write_npy(path, patterned(DType::kUInt8, {4}));
  size_t files = 0;
  for ([[maybe_unused]] const auto& entry : std::filesystem::directory_iterator(dir_)) ++files;
  EXPECT_EQ(files, 1u);  // no temporary left beside it
  expect_error([&] { write_npy(dir_ / "no_such_dir" / "a.npy", patterned(DType::kUInt8, {4})); }, {"no_such_dir"});
}

}  // namespace
}  // namespace fibertune::numpy
