// Run configuration: every setting a user can change is a field of some options struct with a
// default, a help line and a dotted TOML key. A Config binds those fields by key, then fills
// them from TOML files and from `key.sub=value` overrides (the command line's
// `--key.sub=value`), in the order given, later sources winning.
//
//   TrainOptions options;                         // defaults
//   Config config;
//   config.bind("optim.lr", options.optim.lr, "peak learning rate");
//   config.load_file("run.toml");                 // [optim] lr = 5e-5
//   config.set("optim.lr=1e-4");                  // --optim.lr=1e-4
//   write(run_dir / "config.toml", config.to_toml());  // the resolved run config
//
// A key a source names but nothing bound is an error naming the source and the key (with the
// closest bound key when one is near), so a typo never silently leaves a default in place. A
// value of the wrong type is an error naming the source, the key, the expected type and the
// value. Bound fields must outlive the Config; a moved-from Config may only be destroyed or
// assigned to.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <memory>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace fibertune {

class Config {
 public:
  Config();
  ~Config();
  Config(Config&&) noexcept;
  Config& operator=(Config&&) noexcept;

  // Binds `key` (dotted, e.g. "optim.lr"; each part [A-Za-z0-9_-]+) to `field`. The field's
  // value at bind time is its default. Throws fibertune::Error when the key is malformed or
  // already bound, or a bound key is a prefix of another ("optim" and "optim.lr").
  void bind(const std::string& key, bool& field, const std::string& help);
  void bind(const std::string& key, int& field, const std::string& help);
  void bind(const std::string& key, int64_t& field, const std::string& help);
  // A TOML integer >= 0, or a string of decimal digits: TOML integers are signed 64-bit, so
  // to_toml() writes values above 2^63-1 as such a string.
  void bind(const std::string& key, uint64_t& field, const std::string& help);
  void bind(const std::string& key, double& field, const std::string& help);  // integer accepted
  void bind(const std::string& key, std::string& field, const std::string& help);
  // A TOML string, used as written (a relative path stays relative to the working directory,
  // not to the file that set it).
  void bind(const std::string& key, std::filesystem::path& field, const std::string& help);
  void bind(const std::string& key, std::vector<std::string>& field, const std::string& help);
  void bind(const std::string& key, std::vector<int64_t>& field, const std::string& help);
  // An enum (or any value with names): the TOML value is one of `names`' strings.
  template <typename E>
  void bind_enum(const std::string& key, E& field, std::vector<std::pair<std::string, E>> names,
                 const std::string& help) {
    std::vector<std::string> choices;
    for (const auto& [name, value] : names) choices.push_back(name);
    bind_choice(
        key, choices,
        [&field, names] {
          for (const auto& [name, value] : names)
            if (value == field) return name;
          return std::string("?");
        },
        [&field, names](const std::string& chosen) {
          for (const auto& [name, value] : names)
            if (name == chosen) field = value;
        },
        help);
  }

  // Reads a TOML file: nested tables and dotted keys both address bound keys. Throws
  // fibertune::Error naming the file (and line, for parse errors) on malformed TOML, an
  // unbound key or a mistyped value. Fields already set by this file keep them on error.
  void load_file(const std::filesystem::path& path);
  // The same for TOML text; `origin` names it in errors.
  void load_string(std::string_view toml, const std::string& origin);
  // One `key=value` override (a leading "--" is ignored). The value is read as a TOML value
  // (42, 1e-4, true, "text", [1, 2]); a bare word that is not a TOML value is taken as a
  // string (`--policy.name=pi05`), and a comma-separated list of bare words fills a list field
  // (`--data.camera_keys=top,wrist`, `--x.ids=1,2`; an empty value, an empty list). A string,
  // path or enum field takes the text as typed when it is not a quoted TOML string
  // (`--run.tag=2024` is "2024"), and a list field takes a lone element as a one-element list.
  // Throws naming the override: malformed, unknown key (with the closest bound key), or a
  // value of the wrong type.
  void set(std::string_view assignment);

  // Whether `key` was set by a file or an override (not just its default); false for a key
  // that is not bound.
  bool was_set(std::string_view key) const;
  std::vector<std::string> keys() const;  // bound keys, in bind order

  // The resolved values of every bound key as a TOML document grouped into tables by the
  // first key part, each key preceded by its help line as a comment. load_string(to_toml())
  // into identically bound defaults reproduces every value exactly (doubles round-trip).
  std::string to_toml() const;
  // One line per key, in bind order, columns aligned: key, type, default (the value at bind
  // time, as TOML), help.
  std::string help() const;

 public:
  struct Entry;  // one bound key (defined in config.cpp)

 private:
  void bind_choice(const std::string& key, std::vector<std::string> choices, std::function<std::string()> get,
                   std::function<void(const std::string&)> set, const std::string& help);
  std::unique_ptr<std::vector<Entry>> entries_;
};

}  // namespace fibertune
