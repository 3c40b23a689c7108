// PyValue: the plain-data Python objects a restricted unpickle can produce.
//
// A tree of None, bool, int (64-bit), float, str (UTF-8 as pickled), bytes, list, tuple,
// dict (str or int keys, insertion order kept), numeric ndarray (numpy::Array; NumPy scalars
// become 0-d arrays) and object ndarray (a shape and one PyValue per element, C order).
// Accessors throw fibertune::Error "pickled value is a T, not a U"; callers add the file.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>
#include <variant>
#include <vector>

#include "io/numpy/array.h"

namespace fibertune::numpy {

class PyValue;
struct PyDictEntry;

struct PyBytes {
  std::vector<std::byte> data;
};

struct PyList {
  std::vector<PyValue> items;
};

struct PyTuple {
  std::vector<PyValue> items;
};

using PyKey = std::variant<int64_t, std::string>;

struct PyDict {
  std::vector<PyDictEntry> entries;  // in insertion order, keys unique

  // nullptr if absent.
  const PyValue* find(const PyKey& key) const;
  // Throws "pickled dict has no key 'K' (keys: ...)".
  const PyValue& at(const PyKey& key) const;
};

struct PyObjectArray {
  std::vector<int64_t> shape;
  std::vector<PyValue> items;  // numel(shape) elements in C order
};

class PyValue {
 public:
  using None = std::monostate;
  using Variant =
      std::variant<None, bool, int64_t, double, std::string, PyBytes, PyList, PyTuple, PyDict, Array, PyObjectArray>;

  PyValue() = default;  // None
  template <typename T>
  PyValue(T value) : value_(std::move(value)) {}  // NOLINT: implicit, like a variant

  const Variant& variant() const { return value_; }
  template <typename T>
  bool is() const {
    return std::holds_alternative<T>(value_);
  }
  bool is_none() const { return is<None>(); }
  // "None", "bool", "int", "float", "str", "bytes", "list", "tuple", "dict", "ndarray" or
  // "object ndarray", as errors name the type.
  std::string_view type_name() const;

  bool as_bool() const { return get<bool>("bool"); }
  int64_t as_int() const { return get<int64_t>("int"); }
  double as_float() const { return get<double>("float"); }
  const std::string& as_str() const { return get<std::string>("str"); }
  const PyBytes& as_bytes() const { return get<PyBytes>("bytes"); }
  const std::vector<PyValue>& as_list() const { return get<PyList>("list").items; }
  const std::vector<PyValue>& as_tuple() const { return get<PyTuple>("tuple").items; }
  const PyDict& as_dict() const { return get<PyDict>("dict"); }
  const Array& as_array() const { return get<Array>("ndarray"); }
  const PyObjectArray& as_object_array() const { return get<PyObjectArray>("object ndarray"); }

  // as_dict().at(key).
  const PyValue& operator[](std::string_view key) const;
  // The element of a 0-d object array, like ndarray.item() after np.load(allow_pickle=True).
  const PyValue& item() const;

 private:
  template <typename T>
  const T& get(std::string_view wanted) const {
    if (const T* value = std::get_if<T>(&value_)) return *value;
    fail_type(wanted);
  }
  [[noreturn]] void fail_type(std::string_view wanted) const;

  Variant value_;
};

struct PyDictEntry {
  PyKey key;
  PyValue value;
};

}  // namespace fibertune::numpy
