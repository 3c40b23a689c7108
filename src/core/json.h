// Reading fields of parsed JSON (core/json_file.h parses it), with errors that name the file and
// the field: "run/checkpoints/000100/training_step.json.loader: missing field 'epoch'",
// "config.json.max_action_dim: is 100000000, expected 1..1024". `where` is the file, followed
// by the path to the object ("FILE.policy", "FILE.cameras[2]"); each accessor throws
// fibertune::Error. Torch-free, so that every reader built on it can be fuzzed without LibTorch.
#pragma once

#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace fibertune::json {

using Json = nlohmann::json;

// `object[key]`: `object` must be an object and hold `key`.
const Json& field(const Json& object, const char* key, const std::string& where);
// `where` + "." + key: the label of a nested field.
std::string where_in(const std::string& where, const char* key);

std::string string_field(const Json& object, const char* key, const std::string& where);
bool bool_field(const Json& object, const char* key, const std::string& where);
double number_field(const Json& object, const char* key, const std::string& where);
// A non-negative integer that fits in int64 (counts, steps, sizes).
int64_t count_field(const Json& object, const char* key, const std::string& where);
// A non-negative integer of the full uint64 range (seeds).
uint64_t u64_field(const Json& object, const char* key, const std::string& where);

// Optional fields: `fallback` when absent or null. An integer size must lie in [1, max]
// because it sizes buffers before anything else is checked against it.
int64_t size_field_or(const Json& object, const char* key, int64_t fallback, int64_t max, const std::string& where);
double number_field_or(const Json& object, const char* key, double fallback, const std::string& where);

// A number or rectangular nested lists of numbers ([[1, 2], [3, 4]]), flattened in row-major
// order: shape {} for a number, {2, 2} above, {0} for []. The recursion is as deep as the
// document, which core/json_file.h bounds while parsing.
struct NumberArray {
  std::vector<int64_t> shape;
  std::vector<double> values;
};
NumberArray number_array(const Json& value, const std::string& where);
// The inverse: nested lists of `array.values` in `array.shape`.
Json to_json(const NumberArray& array);

}  // namespace fibertune::json
