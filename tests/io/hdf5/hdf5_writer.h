// A minimal HDF5 writer for tests, straight on libhdf5's C API (independent of the reader
// under test): groups, numeric datasets (optionally chunked + gzip, optionally big-endian)
// and string / numeric attributes, so tests can build LIBERO-style files and broken variants.
#pragma once

#include <gtest/gtest.h>
#include <hdf5.h>

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace fibertune::testing {

template <typename T>
hid_t h5_native_type();
template <>
inline hid_t h5_native_type<uint8_t>() {
  return H5T_NATIVE_UINT8;
}
template <>
inline hid_t h5_native_type<int32_t>() {
  return H5T_NATIVE_INT32;
}
template <>
inline hid_t h5_native_type<int64_t>() {
  return H5T_NATIVE_INT64;
}
template <>
inline hid_t h5_native_type<float>() {
  return H5T_NATIVE_FLOAT;
}
template <>
inline hid_t h5_native_type<double>() {
  return H5T_NATIVE_DOUBLE;
}

class H5TestWriter {
 public:
  explicit H5TestWriter(const std::filesystem::path& path) {
    file_ = H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
    EXPECT_GE(file_, 0) << path;
  }
  ~H5TestWriter() { close(); }
  H5TestWriter(const H5TestWriter&) = delete;
  H5TestWriter& operator=(const H5TestWriter&) = delete;

  void close() {
    if (file_ >= 0) H5Fclose(file_);
    file_ = -1;
  }

  // Creates group `path` and any missing groups above it.
  void group(const std::string& path) {
    const hid_t lcpl = H5Pcreate(H5P_LINK_CREATE);
    H5Pset_create_intermediate_group(lcpl, 1);
    const hid_t g = H5Gcreate2(file_, path.c_str(), lcpl, H5P_DEFAULT, H5P_DEFAULT);
    EXPECT_GE(g, 0) << path;
    H5Gclose(g);
    H5Pclose(lcpl);
  }

  // Dataset `path` of `shape` holding `values` (C order). `file_type` < 0 stores the native
  // type; gzip > 0 stores it chunked (one chunk per leading index) and deflated.
  template <typename T>
  void dataset(const std::string& path, const std::vector<hsize_t>& shape, const std::vector<T>& values,
               hid_t file_type = -1, int gzip = 0) {
    const hid_t lcpl = H5Pcreate(H5P_LINK_CREATE);
    H5Pset_create_intermediate_group(lcpl, 1);
    const hid_t space = H5Screate_simple(static_cast<int>(shape.size()), shape.data(), nullptr);
    const hid_t dcpl = H5Pcreate(H5P_DATASET_CREATE);
    if (gzip > 0 && !shape.empty()) {
      std::vector<hsize_t> chunk = shape;
      chunk[0] = 1;
      H5Pset_chunk(dcpl, static_cast<int>(chunk.size()), chunk.data());
      H5Pset_deflate(dcpl, static_cast<unsigned>(gzip));
    }
    const hid_t type = file_type >= 0 ? file_type : h5_native_type<T>();
    const hid_t ds = H5Dcreate2(file_, path.c_str(), type, space, lcpl, dcpl, H5P_DEFAULT);
    EXPECT_GE(ds, 0) << path;
    EXPECT_GE(H5Dwrite(ds, h5_native_type<T>(), H5S_ALL, H5S_ALL, H5P_DEFAULT, values.data()), 0) << path;
    H5Dclose(ds);
    H5Pclose(dcpl);
    H5Sclose(space);
    H5Pclose(lcpl);
  }

  // A scalar string attribute, variable-length UTF-8 (as h5py writes str) or fixed-length
  // null-padded (as h5py writes np.bytes_).
  void string_attribute(const std::string& object, const std::string& name, const std::string& value,
                        bool variable = true) {
    const hid_t type = H5Tcopy(H5T_C_S1);
    H5Tset_cset(type, H5T_CSET_UTF8);
    H5Tset_size(type, variable ? H5T_VARIABLE : value.size() + 2);
    H5Tset_strpad(type, H5T_STR_NULLPAD);
    const hid_t space = H5Screate(H5S_SCALAR);
    const hid_t attr =
        H5Acreate_by_name(file_, object.c_str(), name.c_str(), type, space, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    EXPECT_GE(attr, 0) << object << " " << name;
    if (variable) {
      const char* p = value.c_str();
      EXPECT_GE(H5Awrite(attr, type, &p), 0);
    } else {
      std::string padded = value;
      padded.resize(value.size() + 2, '\0');
      EXPECT_GE(H5Awrite(attr, type, padded.data()), 0);
    }
    H5Aclose(attr);
    H5Sclose(space);
    H5Tclose(type);
  }

  // A numeric attribute: a scalar when `shape` is empty.
  template <typename T>
  void attribute(const std::string& object, const std::string& name, const std::vector<T>& values,
                 const std::vector<hsize_t>& shape = {}) {
    const hid_t space =
        shape.empty() ? H5Screate(H5S_SCALAR) : H5Screate_simple(static_cast<int>(shape.size()), shape.data(), nullptr);
    const hid_t attr = H5Acreate_by_name(file_, object.c_str(), name.c_str(), h5_native_type<T>(), space, H5P_DEFAULT,
                                         H5P_DEFAULT, H5P_DEFAULT);
    EXPECT_GE(attr, 0) << object << " " << name;
    EXPECT_GE(H5Awrite(attr, h5_native_type<T>(), values.data()), 0);
    H5Aclose(attr);
    H5Sclose(space);
  }

 private:
  hid_t file_ = -1;
};

}  // namespace fibertune::testing
