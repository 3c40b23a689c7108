#include "io/numpy/py_value.h"

#include "core/error.h"

namespace fibertune::numpy {

namespace {

std::string key_string(const PyKey& key) {
  if (const auto* text = std::get_if<std::string>(&key)) return "'" + *text + "'";
  return std::to_string(std::get<int64_t>(key));
}

}  // namespace

const PyValue* PyDict::find(const PyKey& key) const {
  for (const PyDictEntry& entry : entries) {
    if (entry.key == key) return &entry.value;
  }
  return nullptr;
}

const PyValue& PyDict::at(const PyKey& key) const {
  if (const PyValue* value = find(key)) return *value;
  std::string keys;
  for (const PyDictEntry& entry : entries) keys += (keys.empty() ? "" : ", ") + key_string(entry.key);
  fail("pickled dict has no key ", key_string(key), " (keys: ", keys, ")");
}

std::string_view PyValue::type_name() const {
  constexpr std::string_view kNames[] = {"None", "bool",  "int",  "float",   "str",           "bytes",
                                         "list", "tuple", "dict", "ndarray", "object ndarray"};
  return kNames[value_.index()];
}

void PyValue::fail_type(std::string_view wanted) const { fail("pickled value is a ", type_name(), ", not a ", wanted); }

const PyValue& PyValue::operator[](std::string_view key) const { return as_dict().at(std::string(key)); }

const PyValue& PyValue::item() const {
  const PyObjectArray& array = as_object_array();
  check(array.items.size() == 1, "item() needs an object array of one element, this one has shape ",
        shape_string(array.shape));
  return array.items[0];
}

}  // namespace fibertune::numpy
