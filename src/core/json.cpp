#include "core/json.h"

#include "core/error.h"

namespace fibertune::json {

const Json& field(const Json& object, const char* key, const std::string& where) {
  check(object.is_object(), where, ": expected a JSON object, got ", object.type_name());
  const auto it = object.find(key);
  check(it != object.end(), where, ": missing field '", key, "'");
  return *it;
}

std::string where_in(const std::string& where, const char* key) { return where + "." + key; }

std::string string_field(const Json& object, const char* key, const std::string& where) {
  const auto& v = field(object, key, where);
  check(v.is_string(), where_in(where, key), ": expected a string, got ", v.dump());
  return v.get<std::string>();
}

bool bool_field(const Json& object, const char* key, const std::string& where) {
  const auto& v = field(object, key, where);
  check(v.is_boolean(), where_in(where, key), ": expected true or false, got ", v.dump());
  return v.get<bool>();
}

double number_field(const Json& object, const char* key, const std::string& where) {
  const auto& v = field(object, key, where);
  check(v.is_number(), where_in(where, key), ": expected a number, got ", v.dump());
  return v.get<double>();
}

uint64_t u64_field(const Json& object, const char* key, const std::string& where) {
  const auto& v = field(object, key, where);
  check(v.is_number_integer() && (v.is_number_unsigned() || v.get<int64_t>() >= 0), where_in(where, key),
        ": expected a non-negative integer, got ", v.dump());
  return v.get<uint64_t>();
}

int64_t count_field(const Json& object, const char* key, const std::string& where) {
  const auto value = u64_field(object, key, where);
  check(value <= static_cast<uint64_t>(std::numeric_limits<int64_t>::max()), where_in(where, key),
        ": expected a non-negative integer, got ", value);
  return static_cast<int64_t>(value);
}

int64_t size_field_or(const Json& object, const char* key, int64_t fallback, int64_t max, const std::string& where) {
  const auto it = object.find(key);
  if (it == object.end() || it->is_null()) return fallback;
  check(it->is_number_integer(), where_in(where, key), ": expected an integer, got ", it->dump());
  int64_t value = -1;  // out of range unless it fits
  if (!it->is_number_unsigned())
    value = it->get<int64_t>();
  else if (it->get<uint64_t>() <= static_cast<uint64_t>(max))
    value = static_cast<int64_t>(it->get<uint64_t>());
  check(value >= 1 && value <= max, where_in(where, key), ": is ", it->dump(), ", expected 1..", max);
  return value;
}

double number_field_or(const Json& object, const char* key, double fallback, const std::string& where) {
  const auto it = object.find(key);
  if (it == object.end() || it->is_null()) return fallback;
  check(it->is_number(), where_in(where, key), ": expected a number, got ", it->dump());
  return it->get<double>();
}

namespace {

void flatten(const Json& v, size_t depth, const std::vector<int64_t>& shape, const std::string& where,
             std::vector<double>& out) {
  if (depth == shape.size()) {
    check(v.is_number(), where, ": expected a number, got ", v.type_name());
    out.push_back(v.get<double>());
    return;
  }
  check(v.is_array() && static_cast<int64_t>(v.size()) == shape[depth], where, ": expected a rectangular list (",
        shape[depth], " entries at depth ", depth, ")");
  for (const auto& item : v) flatten(item, depth + 1, shape, where, out);
}

Json nest(const NumberArray& a, size_t depth, size_t& next) {
  if (depth == a.shape.size()) return a.values[next++];
  Json out = Json::array();
  for (int64_t i = 0; i < a.shape[depth]; ++i) out.push_back(nest(a, depth + 1, next));
  return out;
}

}  // namespace

NumberArray number_array(const Json& value, const std::string& where) {
  NumberArray a;
  // The shape is read along the first entries; flatten() then checks every list against it.
  for (const Json* probe = &value; probe->is_array(); probe = &probe->front()) {
    a.shape.push_back(static_cast<int64_t>(probe->size()));
    if (probe->empty()) break;
  }
  flatten(value, 0, a.shape, where, a.values);
  return a;
}

Json to_json(const NumberArray& array) {
  int64_t count = 1;
  for (const auto n : array.shape) count *= n;
  check(count == static_cast<int64_t>(array.values.size()), "NumberArray: ", array.values.size(),
        " values for a shape of ", count);
  size_t next = 0;
  return nest(array, 0, next);
}

}  // namespace fibertune::json
