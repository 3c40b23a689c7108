#include "core/config.h"

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <limits>
#include <map>
#include <optional>
#include <sstream>

#include <fmt/format.h>

#include "core/config_text.h"
#include "core/error.h"
#include "core/toml_ascii.h"

// toml++ is used header-only and only here, so no other translation unit pays for parsing it.
//
// toml++ 3.3 (Debian 12) reaches parser states that its own assertions catch on some malformed
// input (e.g. "[=", a table header without a key). With NDEBUG those assertions become
// __builtin_assume hints, i.e. undefined behaviour, so toml++ is compiled here with its
// assertions on, and they throw TomlCheckFailed, which load_string reports as malformed TOML.
namespace fibertune {
[[noreturn]] void toml_check_failed(const char* expression);
}  // namespace fibertune
#ifdef NDEBUG
#define FIBERTUNE_CONFIG_NDEBUG
#undef NDEBUG
#endif
#define TOML_ASSERT(expr) ((expr) ? static_cast<void>(0) : ::fibertune::toml_check_failed(#expr))
#define TOML_HEADER_ONLY 1
#define TOML_EXCEPTIONS 1
#include <toml++/toml.h>
#ifdef FIBERTUNE_CONFIG_NDEBUG
#define NDEBUG
#undef FIBERTUNE_CONFIG_NDEBUG
#endif

namespace fibertune {
namespace {

// A toml++ internal check that failed (see the include above): the input was malformed.
struct TomlCheckFailed {
  const char* expression;
};

}  // namespace

void toml_check_failed(const char* expression) { throw TomlCheckFailed{expression}; }

namespace {

// How set() reads a value that is not a TOML value (a bare word).
enum class BareWords {
  kNone,        // an error: the field wants a number or a boolean
  kString,      // the text itself: string, path, enum
  kStringList,  // comma-separated strings
  kIntList,     // comma-separated integers
};

}  // namespace

struct Config::Entry {
  std::string key;
  std::string type;  // as help() and type errors name it
  std::string help;
  std::string default_text;  // TOML text of the value at bind time
  BareWords bare = BareWords::kNone;
  std::function<std::string()> format;  // the current value as TOML text
  // Checks `node` against the field's type and stores it; returns an error description
  // ("got ...") instead of storing when it does not fit.
  std::function<std::optional<std::string>(const toml::node&)> assign;
  bool was_set = false;
};

namespace {

using config_text::closest;
using config_text::escape;
using config_text::format_double;
using config_text::format_list;
using config_text::format_uint64;
using config_text::quote;
using config_text::trim;
using config_text::valid_key;
using config_text::valid_key_part;

// What a mistyped value was, for error messages: `string "abc"`, `integer 42`, `table`.
std::string describe(const toml::node& node) {
  switch (node.type()) {
    case toml::node_type::string: return "string " + quote(**node.as_string());
    case toml::node_type::integer: return fmt::format("integer {}", **node.as_integer());
    case toml::node_type::floating_point: return "float " + format_double(**node.as_floating_point());
    case toml::node_type::boolean: return std::string("boolean ") + (**node.as_boolean() ? "true" : "false");
    case toml::node_type::array: return "an array";
    case toml::node_type::table: return "a table";
    case toml::node_type::date: return "a date";
    case toml::node_type::time: return "a time";
    case toml::node_type::date_time: return "a date-time";
    default: return "nothing";
  }
}

std::optional<std::string> got(const toml::node& node) { return "got " + describe(node); }

template <typename Int>
std::optional<std::string> read_integer(const toml::node& node, Int& out) {
  const auto* integer = node.as_integer();
  if (!integer) return got(node);
  const int64_t value = **integer;
  if (value < static_cast<int64_t>(std::numeric_limits<Int>::min()) ||
      value > static_cast<int64_t>(std::numeric_limits<Int>::max()))
    return "got integer " + std::to_string(value) + ", out of range";
  out = static_cast<Int>(value);
  return std::nullopt;
}

std::optional<std::string> read_uint64(const toml::node& node, uint64_t& out) {
  if (const auto* integer = node.as_integer()) {
    if (**integer < 0) return "got integer " + std::to_string(**integer) + ", which is negative";
    out = static_cast<uint64_t>(**integer);
    return std::nullopt;
  }
  if (const auto* text = node.as_string()) {
    const std::string& digits = **text;
    uint64_t value = 0;
    const auto [end, ec] = std::from_chars(digits.data(), digits.data() + digits.size(), value);
    if (!digits.empty() && ec == std::errc() && end == digits.data() + digits.size()) {
      out = value;
      return std::nullopt;
    }
  }
  return got(node);
}

std::optional<std::string> read_double(const toml::node& node, double& out) {
  if (const auto* number = node.as_floating_point()) {
    out = **number;
    return std::nullopt;
  }
  if (const auto* integer = node.as_integer()) {
    out = static_cast<double>(**integer);
    return std::nullopt;
  }
  return got(node);
}

template <typename T, typename ReadOne>
std::optional<std::string> read_list(const toml::node& node, std::vector<T>& out, ReadOne read_one) {
  const auto* array = node.as_array();
  if (!array) return got(node);
  std::vector<T> values(array->size());
  for (size_t i = 0; i < array->size(); ++i) {
    if (auto error = read_one(*array->get(i), values[i]))
      return "got " + describe(*array->get(i)) + " at index " + std::to_string(i);
  }
  out = std::move(values);
  return std::nullopt;
}

std::optional<std::string> read_string(const toml::node& node, std::string& out) {
  const auto* text = node.as_string();
  if (!text) return got(node);
  out = **text;
  return std::nullopt;
}

// "file.toml:3" for a node that knows its line, else the origin alone.
std::string where(const std::string& origin, const toml::source_region& region) {
  if (region.begin.line == 0) return origin;
  return origin + ":" + std::to_string(region.begin.line);
}

}  // namespace

Config::Config() : entries_(std::make_unique<std::vector<Entry>>()) {}
Config::~Config() = default;
Config::Config(Config&&) noexcept = default;
Config& Config::operator=(Config&&) noexcept = default;

namespace {

// Checks a new key against the bound ones (format, duplicates, table/value clashes).
void check_new_key(const std::vector<Config::Entry>& entries, const std::string& key) {
  check(valid_key(key), "Config: key '", key, "' is malformed (expected dotted parts of letters, digits, '_' or '-')");
  for (const auto& entry : entries) {
    check(entry.key != key, "Config: key '", key, "' is bound twice");
    const auto& [shorter, longer] =
        entry.key.size() < key.size() ? std::pair(entry.key, key) : std::pair(key, entry.key);
    check(!(longer.size() > shorter.size() && longer.compare(0, shorter.size(), shorter) == 0 &&
            longer[shorter.size()] == '.'),
          "Config: keys '", shorter, "' and '", longer,
          "' cannot both be bound (the first would be a table holding the second)");
  }
}

// The one place an Entry is built from a field, a formatter and a reader.
template <typename T, typename Format, typename Read>
void add_entry(std::vector<Config::Entry>& entries, const std::string& key, const std::string& type,
               const std::string& help, BareWords bare, T& field, Format format, Read read) {
  check_new_key(entries, key);
  Config::Entry entry;
  entry.key = key;
  entry.type = type;
  entry.help = help;
  entry.bare = bare;
  entry.format = [&field, format] { return format(field); };
  entry.default_text = entry.format();
  entry.assign = [&field, read](const toml::node& node) -> std::optional<std::string> {
    T value = field;
    if (auto error = read(node, value)) return error;
    field = std::move(value);
    return std::nullopt;
  };
  entries.push_back(std::move(entry));
}

}  // namespace

void Config::bind(const std::string& key, bool& field, const std::string& help) {
  add_entry(
      *entries_, key, "bool", help, BareWords::kNone, field, [](bool v) { return std::string(v ? "true" : "false"); },
      [](const toml::node& node, bool& out) -> std::optional<std::string> {
        const auto* value = node.as_boolean();
        if (!value) return got(node);
        out = **value;
        return std::nullopt;
      });
}

void Config::bind(const std::string& key, int& field, const std::string& help) {
  add_entry(
      *entries_, key, "int", help, BareWords::kNone, field, [](int v) { return std::to_string(v); }, read_integer<int>);
}

void Config::bind(const std::string& key, int64_t& field, const std::string& help) {
  add_entry(
      *entries_, key, "int64", help, BareWords::kNone, field, [](int64_t v) { return std::to_string(v); },
      read_integer<int64_t>);
}

void Config::bind(const std::string& key, uint64_t& field, const std::string& help) {
  add_entry(*entries_, key, "uint64", help, BareWords::kNone, field, format_uint64, read_uint64);
}

void Config::bind(const std::string& key, double& field, const std::string& help) {
  add_entry(*entries_, key, "double", help, BareWords::kNone, field, format_double, read_double);
}

void Config::bind(const std::string& key, std::string& field, const std::string& help) {
  add_entry(
      *entries_, key, "string", help, BareWords::kString, field, [](const std::string& v) { return quote(v); },
      read_string);
}

void Config::bind(const std::string& key, std::filesystem::path& field, const std::string& help) {
  add_entry(
      *entries_, key, "path", help, BareWords::kString, field,
      [](const std::filesystem::path& v) { return quote(v.string()); },
      [](const toml::node& node, std::filesystem::path& out) -> std::optional<std::string> {
        std::string text;
        if (auto error = read_string(node, text)) return error;
        out = text;
        return std::nullopt;
      });
}

void Config::bind(const std::string& key, std::vector<std::string>& field, const std::string& help) {
  add_entry(
      *entries_, key, "list of strings", help, BareWords::kStringList, field,
      [](const std::vector<std::string>& v) { return format_list(v, [](const std::string& s) { return quote(s); }); },
      [](const toml::node& node, std::vector<std::string>& out) { return read_list(node, out, read_string); });
}

void Config::bind(const std::string& key, std::vector<int64_t>& field, const std::string& help) {
  add_entry(
      *entries_, key, "list of int64", help, BareWords::kIntList, field,
      [](const std::vector<int64_t>& v) { return format_list(v, [](int64_t i) { return std::to_string(i); }); },
      [](const toml::node& node, std::vector<int64_t>& out) { return read_list(node, out, read_integer<int64_t>); });
}

void Config::bind_choice(const std::string& key, std::vector<std::string> choices, std::function<std::string()> get,
                         std::function<void(const std::string&)> set, const std::string& help) {
  check_new_key(*entries_, key);
  check(!choices.empty(), "Config: key '", key, "' is bound to an enum with no names");
  std::string type = "one of ";
  for (size_t i = 0; i < choices.size(); ++i) type += (i ? "|" : "") + choices[i];
  Entry entry;
  entry.key = key;
  entry.type = type;
  entry.help = help;
  entry.bare = BareWords::kString;
  entry.format = [get] { return quote(get()); };
  entry.default_text = entry.format();
  entry.assign = [choices, set](const toml::node& node) -> std::optional<std::string> {
    const auto* text = node.as_string();
    if (!text) return got(node);
    if (std::find(choices.begin(), choices.end(), **text) == choices.end()) {
      std::string error = "got " + quote(**text);
      const std::string near = closest(**text, choices);
      if (!near.empty()) error += " (did you mean '" + near + "'?)";
      return error;
    }
    set(**text);
    return std::nullopt;
  };
  entries_->push_back(std::move(entry));
}

namespace {

std::string expected(const Config::Entry& entry) {
  if (entry.type == "double") return "a double (TOML float or integer)";
  if (entry.type == "uint64") return "a uint64 (TOML integer >= 0)";
  if (entry.type == "path") return "a path (TOML string)";
  if (entry.type.starts_with("one of ")) return entry.type;
  if (entry.type.starts_with("list")) return "a " + entry.type + " (TOML array)";
  if (entry.type == "int") return "an int (32-bit TOML integer)";
  if (entry.type == "int64") return "an int64 (TOML integer)";
  if (entry.type == "bool") return "a bool (true or false)";
  return "a " + entry.type;
}

void assign_or_fail(Config::Entry& entry, const toml::node& node, const std::string& where) {
  if (auto error = entry.assign(node)) fail(where, ": key '", entry.key, "' expects ", expected(entry), ", ", *error);
  entry.was_set = true;
}

template <typename Entries>
auto* find_entry(Entries& entries, std::string_view key) {
  for (auto& entry : entries)
    if (entry.key == key) return &entry;
  return static_cast<decltype(&entries[0])>(nullptr);
}

std::vector<std::string> all_keys(const std::vector<Config::Entry>& entries) {
  std::vector<std::string> keys;
  for (const auto& entry : entries) keys.push_back(entry.key);
  return keys;
}

[[noreturn]] void fail_unknown(const std::string& where, const std::string& key,
                               const std::vector<Config::Entry>& entries) {
  const std::string near = closest(key, all_keys(entries));
  if (near.empty()) fail(where, ": unknown key '", key, "'");
  fail(where, ": unknown key '", key, "' (did you mean '", near, "'?)");
}

// The first bound key inside table `path` ("optim" -> "optim.lr"); empty when none is.
std::string first_key_under(std::string_view path, const std::vector<Config::Entry>& entries) {
  for (const auto& entry : entries)
    if (entry.key.size() > path.size() && entry.key.compare(0, path.size(), path) == 0 && entry.key[path.size()] == '.')
      return entry.key;
  return {};
}

bool is_table_of_bound_keys(std::string_view path, const std::vector<Config::Entry>& entries) {
  return !first_key_under(path, entries).empty();
}

// One value a document assigns: its full dotted key and node.
struct Leaf {
  std::string key;
  const toml::node* node;
};

// Flattens nested tables (and dotted keys, which toml++ parses into nested tables) into leaves.
// A table is descended into unless its own path is a bound key (then it is a mistyped value).
void flatten(const toml::table& table, const std::string& prefix, const std::string& origin,
             const std::vector<Config::Entry>& entries, std::vector<Leaf>& leaves) {
  for (const auto& [part, node] : table) {
    const std::string key = prefix.empty() ? std::string(part.str()) : prefix + "." + std::string(part.str());
    if (!valid_key_part(part.str()))
      fail(where(origin, part.source()), ": key part '", escape(part.str(), 0), "' in '", escape(key, 0),
           "' is not made of letters, digits, '_' or '-' (a quoted key is one part, not dotted)");
    if (const auto* inner = node.as_table(); inner && !find_entry(entries, key)) {
      if (inner->empty() && !is_table_of_bound_keys(key, entries))
        fail_unknown(where(origin, node.source()), key, entries);
      flatten(*inner, key, origin, entries, leaves);
    } else {
      leaves.push_back({key, &node});
    }
  }
}

}  // namespace

void Config::load_string(std::string_view toml, const std::string& origin) {
  const std::string ascii = ascii_document(toml, origin);
  toml::table document;
  try {
    document = toml::parse(ascii, origin);
  } catch (const toml::parse_error& error) {
    const auto& begin = error.source().begin;
    fail(origin, ":", begin.line, ":", begin.column, ": malformed TOML: ", error.description());
  } catch (const TomlCheckFailed& check) {
    fail(origin, ": malformed TOML (the parser's check '", check.expression, "' failed)");
  }
  std::vector<Leaf> leaves;
  flatten(document, "", origin, *entries_, leaves);
  // toml++ tables iterate in key order; apply in document order so the first error reported
  // is the first in the file.
  std::stable_sort(leaves.begin(), leaves.end(), [](const Leaf& a, const Leaf& b) {
    const auto& pa = a.node->source().begin;
    const auto& pb = b.node->source().begin;
    return std::pair(pa.line, pa.column) < std::pair(pb.line, pb.column);
  });
  for (const auto& leaf : leaves) {
    const std::string at = where(origin, leaf.node->source());
    Entry* entry = find_entry(*entries_, leaf.key);
    if (!entry) {
      if (const std::string inside = first_key_under(leaf.key, *entries_); !inside.empty())
        fail(at, ": key '", leaf.key, "' is a table of settings (e.g. '", inside, "'), got ", describe(*leaf.node));
      fail_unknown(at, leaf.key, *entries_);
    }
    assign_or_fail(*entry, *leaf.node, at);
  }
}

void Config::load_file(const std::filesystem::path& path) {
  std::error_code ec;
  // A directory opens as a stream that reads nothing, which would load as an empty config.
  if (std::filesystem::is_directory(path, ec)) fail(path.string(), ": is a directory, not a config file");
  std::ifstream in(path, std::ios::binary);
  if (!in) fail(path.string(), ": cannot open the config file");
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad()) fail(path.string(), ": cannot read the config file");
  load_string(text.str(), path.string());
}

namespace {

// Parses `text` as one TOML value; nullopt when it is not one.
std::optional<toml::table> parse_value(std::string_view text) {
  if (trim(text).empty()) return std::nullopt;
  std::string document;
  try {
    document = ascii_document("v = " + std::string(text), "value");
  } catch (const Error&) {
    return std::nullopt;  // not TOML: a bare word
  }
  try {
    toml::table table = toml::parse(document);
    if (table.size() == 1 && table.contains("v")) return table;
  } catch (const toml::parse_error&) {
  } catch (const TomlCheckFailed&) {}
  return std::nullopt;
}

std::vector<std::string> split_commas(std::string_view text) {
  std::vector<std::string> parts;
  if (trim(text).empty()) return parts;
  size_t start = 0;
  while (true) {
    const size_t comma = text.find(',', start);
    parts.emplace_back(trim(text.substr(start, comma == std::string_view::npos ? comma : comma - start)));
    if (comma == std::string_view::npos) return parts;
    start = comma + 1;
  }
}

}  // namespace

void Config::set(std::string_view assignment) {
  if (!valid_utf8(assignment)) {
    std::string shown;
    for (const char c : assignment) {
      if (static_cast<unsigned char>(c) < 0x80) {
        shown += escape(std::string_view(&c, 1), 0);
      } else {
        shown += fmt::format("\\x{:02x}", static_cast<unsigned char>(c));
      }
    }
    fail("override '", shown, "': not valid UTF-8 (a TOML config holds only UTF-8 text)");
  }
  const std::string where = "override '" + escape(assignment, 0) + "'";
  std::string_view text = assignment;
  if (text.substr(0, 2) == "--") text.remove_prefix(2);  // as typed on the command line
  const size_t equals = text.find('=');
  if (equals == std::string_view::npos) fail(where, ": expected key=value");
  const std::string key(trim(text.substr(0, equals)));
  const std::string_view raw = trim(text.substr(equals + 1));
  if (!valid_key(key))
    fail(where, ": malformed key '", escape(key, 0), "' (expected dotted parts of letters, digits, '_' or '-')");
  Entry* entry = find_entry(*entries_, key);
  if (!entry) {
    if (const std::string inside = first_key_under(key, *entries_); !inside.empty())
      fail(where, ": key '", key, "' is a table of settings (e.g. '", inside, "'), not a value");
    fail_unknown(where, key, *entries_);
  }

  // A TOML value as such, unless the field takes text and the value is not text (then the
  // text as typed: `--policy.name=2024` is the string "2024").
  std::optional<toml::table> parsed = parse_value(raw);
  const toml::node* node = parsed ? parsed->get("v") : nullptr;
  toml::table fallback;
  const auto use = [&](auto&& value) {
    fallback.insert_or_assign("v", std::forward<decltype(value)>(value));
    node = fallback.get("v");
  };
  switch (entry->bare) {
    case BareWords::kNone: break;
    case BareWords::kString:
      if (!node || !node->is_string()) use(std::string(raw));
      break;
    case BareWords::kStringList:
      if (node && node->is_string()) {
        use(toml::array{**node->as_string()});
      } else if (!node || !node->is_array()) {
        toml::array list;
        for (auto& part : split_commas(raw)) list.push_back(std::move(part));
        use(std::move(list));
      }
      break;
    case BareWords::kIntList:
      if (node && node->is_integer()) {
        use(toml::array{**node->as_integer()});
      } else if (!node) {
        toml::array list;
        for (const auto& part : split_commas(raw)) {
          auto element = parse_value(part);
          if (!element || !element->get("v")->is_integer())
            fail(where, ": key '", key, "' expects ", expected(*entry), ", got '", escape(part, 0), "' in the list");
          list.push_back(**element->get("v")->as_integer());
        }
        use(std::move(list));
      }
      break;
  }
  if (!node) fail(where, ": key '", key, "' expects ", expected(*entry), ", got '", escape(raw, 0), "'");
  assign_or_fail(*entry, *node, where);
}

bool Config::was_set(std::string_view key) const {
  const Entry* entry = find_entry(*entries_, key);
  return entry && entry->was_set;
}

std::vector<std::string> Config::keys() const { return all_keys(*entries_); }

namespace {

std::string comment(const std::string& help) {
  std::string out;
  std::istringstream lines(help);
  std::string line;
  while (std::getline(lines, line)) out += line.empty() ? "#\n" : "# " + line + "\n";
  return out;
}

}  // namespace

std::string Config::to_toml() const {
  // Tables by first key part, in the order their first key was bound; keys with one part
  // come first, before any table header (TOML puts them in the root table only there).
  std::vector<std::string> tables;
  std::map<std::string, std::vector<const Entry*>> by_table;
  for (const auto& entry : *entries_) {
    const size_t dot = entry.key.find('.');
    const std::string table = dot == std::string::npos ? "" : entry.key.substr(0, dot);
    if (!by_table.count(table)) tables.push_back(table);
    by_table[table].push_back(&entry);
  }
  std::stable_partition(tables.begin(), tables.end(), [](const std::string& t) { return t.empty(); });
  std::string out;
  for (const auto& table : tables) {
    if (!table.empty()) {
      if (!out.empty()) out += "\n";
      out += "[" + table + "]\n";
    }
    for (const Entry* entry : by_table[table]) {
      out += comment(entry->help);
      out += (table.empty() ? entry->key : entry->key.substr(table.size() + 1)) + " = " + entry->format() + "\n";
    }
  }
  return out;
}

std::string Config::help() const {
  // Long defaults (a list, a path) would push every help line right; past this width a
  // default just takes the room it needs on its line.
  constexpr size_t kMaxDefaultWidth = 24;
  size_t key_width = 0, type_width = 0, default_width = 0;
  for (const auto& entry : *entries_) {
    key_width = std::max(key_width, entry.key.size());
    type_width = std::max(type_width, entry.type.size());
    if (entry.default_text.size() <= kMaxDefaultWidth)
      default_width = std::max(default_width, entry.default_text.size());
  }
  std::string out;
  for (const auto& entry : *entries_) {
    std::string line = entry.key;
    line.resize(key_width + 2, ' ');
    line += entry.type;
    line.resize(key_width + 2 + type_width + 2, ' ');
    line += "default " + entry.default_text;
    const size_t help_column = key_width + 2 + type_width + 2 + 8 + default_width + 2;
    line.resize(std::max(line.size() + 2, help_column), ' ');
    std::string help = entry.help;
    std::replace(help.begin(), help.end(), '\n', ' ');
    line += help;
    while (!line.empty() && line.back() == ' ') line.pop_back();
    out += line + "\n";
  }
  return out;
}

}  // namespace fibertune
