// Config: binding, TOML files (nested tables and dotted keys), key=value overrides, the
// resolved-config round trip, help, and the one-line error for each way a source can be wrong.
#include "core/config.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <limits>
#include <string>
#include <vector>

#include "core/error.h"
#include "support/test_support.h"

namespace fibertune {
namespace {

namespace fs = std::filesystem;
using testing::expect_error;
using testing::TempDirTest;

enum class Variant { kBaseline, kFullToken, kFiberTune };

// One field of every bindable type, with non-trivial defaults.
struct Options {
  bool flag = false;
  int count = 3;
  int64_t steps = 6000;
  uint64_t seed = 1000;
  double lr = 5e-5;
  std::string name = "pi05";
  fs::path output = "runs/a";
  std::vector<std::string> cameras = {"top"};
  std::vector<int64_t> ids = {1, 2};
  Variant variant = Variant::kFiberTune;
  int64_t batch = 8;  // a three-part key: data.loader.batch_size
};

void bind_all(Config& config, Options& o) {
  config.bind("train.flag", o.flag, "a switch");
  config.bind("train.count", o.count, "an int");
  config.bind("train.steps", o.steps, "optimiser steps");
  config.bind("train.seed", o.seed, "the seed");
  config.bind("optim.lr", o.lr, "peak learning rate");
  config.bind("policy.name", o.name, "policy name");
  config.bind("train.output_dir", o.output, "run directory");
  config.bind("data.camera_keys", o.cameras, "camera keys");
  config.bind("data.episodes", o.ids, "episode ids");
  config.bind_enum(
      "objective.variant", o.variant,
      {{"baseline", Variant::kBaseline}, {"full-token", Variant::kFullToken}, {"fibertune", Variant::kFiberTune}},
      "objective variant");
  config.bind("data.loader.batch_size", o.batch, "samples per micro-batch");
}

class ConfigTest : public TempDirTest {
 protected:
  void SetUp() override {
    TempDirTest::SetUp();
    bind_all(config_, o_);
  }
  Options o_;
  Config config_;
};

TEST_F(ConfigTest, BindingKeepsDefaultsAndOrder) {
  EXPECT_EQ(o_.lr, 5e-5);
  EXPECT_EQ(o_.variant, Variant::kFiberTune);
  const std::vector<std::string> expected = {
      "train.flag",    "train.count",       "train.steps",           "train.seed",
      "optim.lr",      "policy.name",       "train.output_dir",      "data.camera_keys",
      "data.episodes", "objective.variant", "data.loader.batch_size"};
  EXPECT_EQ(config_.keys(), expected);
  for (const auto& key : expected) EXPECT_FALSE(config_.was_set(key)) << key;
  EXPECT_FALSE(config_.was_set("no.such"));
}

TEST_F(ConfigTest, LoadsEveryType) {
  config_.load_string(R"(
[train]
flag = true
count = -7
steps = 9000000000
seed = 42
output_dir = "out/run 1"

[optim]
lr = 1e-4

[policy]
name = "pi0"

[data]
camera_keys = ["top", "wrist", ""]
episodes = [5, -3, 9000000000]
loader.batch_size = 32

[objective]
variant = "full-token"
)",
                      "run.toml");
  EXPECT_TRUE(o_.flag);
  EXPECT_EQ(o_.count, -7);
  EXPECT_EQ(o_.steps, 9000000000);
  EXPECT_EQ(o_.seed, 42u);
  EXPECT_EQ(o_.output, fs::path("out/run 1"));
  EXPECT_EQ(o_.lr, 1e-4);
  EXPECT_EQ(o_.name, "pi0");
  EXPECT_EQ(o_.cameras, (std::vector<std::string>{"top", "wrist", ""}));
  EXPECT_EQ(o_.ids, (std::vector<int64_t>{5, -3, 9000000000}));
  EXPECT_EQ(o_.batch, 32);
  EXPECT_EQ(o_.variant, Variant::kFullToken);
  for (const auto& key : config_.keys()) EXPECT_TRUE(config_.was_set(key)) << key;
}

TEST_F(ConfigTest, DottedKeysAndTablesAddressTheSameFields) {
  config_.load_string("optim.lr = 2e-4\ndata.loader.batch_size = 4\n", "dotted");
  EXPECT_EQ(o_.lr, 2e-4);
  EXPECT_EQ(o_.batch, 4);
  config_.load_string("[data.loader]\nbatch_size = 5\n[optim]\nlr = 3e-4\n", "headers");
  EXPECT_EQ(o_.batch, 5);
  EXPECT_EQ(o_.lr, 3e-4);
  config_.load_string("data = { loader = { batch_size = 6 } }\n", "inline");
  EXPECT_EQ(o_.batch, 6);
  // A file that names only some keys leaves the others alone.
  EXPECT_EQ(o_.steps, 6000);
  EXPECT_FALSE(config_.was_set("train.steps"));
  EXPECT_TRUE(config_.was_set("optim.lr"));
}

TEST_F(ConfigTest, IntegersFillDoublesAndUint64TakesDecimalStrings) {
  config_.load_string("[optim]\nlr = 2\n[train]\nseed = \"18446744073709551615\"\n", "x.toml");
  EXPECT_EQ(o_.lr, 2.0);
  EXPECT_EQ(o_.seed, std::numeric_limits<uint64_t>::max());
  config_.load_string("optim.lr = -inf\n", "x.toml");
  EXPECT_EQ(o_.lr, -std::numeric_limits<double>::infinity());
}

TEST_F(ConfigTest, LaterSourcesWin) {
  const fs::path file = dir_ / "run.toml";
  testing::write_bytes(file, "[optim]\nlr = 1e-3\n[train]\nsteps = 10\n");
  config_.load_string("optim.lr = 1e-2\ntrain.count = 1\n", "defaults.toml");
  config_.load_file(file);
  config_.set("optim.lr=7e-5");
  EXPECT_EQ(o_.lr, 7e-5);   // override beats both files
  EXPECT_EQ(o_.steps, 10);  // the file's value
  EXPECT_EQ(o_.count, 1);   // the earlier file's, untouched by the later one
  config_.load_file(file);
  EXPECT_EQ(o_.lr, 1e-3);  // order, not kind of source, decides
}

TEST_F(ConfigTest, OverridesReadTomlValuesAndBareWords) {
  config_.set("--train.flag=true");
  config_.set("train.count=12");
  config_.set("train.seed=7");
  config_.set("optim.lr=1e-4");
  config_.set("policy.name=pi05-tiny");        // bare word
  config_.set("train.output_dir=runs/b c");    // bare path with a space
  config_.set("objective.variant=baseline");   // bare enum name
  config_.set("data.camera_keys=top, wrist");  // comma-separated bare words
  config_.set("data.episodes=4,5,6");
  EXPECT_TRUE(o_.flag);
  EXPECT_EQ(o_.count, 12);
  EXPECT_EQ(o_.seed, 7u);
  EXPECT_EQ(o_.lr, 1e-4);
  EXPECT_EQ(o_.name, "pi05-tiny");
  EXPECT_EQ(o_.output, fs::path("runs/b c"));
  EXPECT_EQ(o_.variant, Variant::kBaseline);
  EXPECT_EQ(o_.cameras, (std::vector<std::string>{"top", "wrist"}));
  EXPECT_EQ(o_.ids, (std::vector<int64_t>{4, 5, 6}));

  config_.set("policy.name=\"a, b\"");  // quoted: one string, commas and all
  EXPECT_EQ(o_.name, "a, b");
  config_.set("policy.name=2024");  // a string field takes the text as typed
  EXPECT_EQ(o_.name, "2024");
  config_.set("data.camera_keys=[\"x\", \"y,z\"]");
  EXPECT_EQ(o_.cameras, (std::vector<std::string>{"x", "y,z"}));
  config_.set("data.camera_keys=\"solo, cam\"");
  EXPECT_EQ(o_.cameras, (std::vector<std::string>{"solo, cam"}));
  config_.set("data.camera_keys=");
  EXPECT_TRUE(o_.cameras.empty());
  config_.set("data.episodes=[7, 8]");
  EXPECT_EQ(o_.ids, (std::vector<int64_t>{7, 8}));
  config_.set("data.episodes=9");
  EXPECT_EQ(o_.ids, (std::vector<int64_t>{9}));
  config_.set("data.episodes=");
  EXPECT_TRUE(o_.ids.empty());
  config_.set("data.loader.batch_size=2");
  EXPECT_EQ(o_.batch, 2);
  EXPECT_TRUE(config_.was_set("data.loader.batch_size"));
}

TEST_F(ConfigTest, ToTomlRoundTripsExactly) {
  o_.flag = true;
  o_.count = std::numeric_limits<int>::min();
  o_.steps = std::numeric_limits<int64_t>::max();
  o_.seed = std::numeric_limits<uint64_t>::max();
  o_.lr = 0.1 + 0.2;  // 0.30000000000000004: needs all 17 digits
  o_.name = "quote \" backslash \\ tab \t newline \n bell \x07 utf-8 \xc3\xa9";
  o_.output = "/tmp/with space/x.toml";
  o_.cameras = {"", "a,b", "[x]"};
  o_.ids = {std::numeric_limits<int64_t>::min(), 0, 42};
  o_.variant = Variant::kFullToken;
  o_.batch = 1;
  const std::string text = config_.to_toml();

  Options fresh;
  Config reread;
  bind_all(reread, fresh);
  reread.load_string(text, "resolved");
  EXPECT_EQ(fresh.flag, o_.flag);
  EXPECT_EQ(fresh.count, o_.count);
  EXPECT_EQ(fresh.steps, o_.steps);
  EXPECT_EQ(fresh.seed, o_.seed);
  EXPECT_EQ(fresh.lr, o_.lr);
  EXPECT_EQ(fresh.name, o_.name);
  EXPECT_EQ(fresh.output, o_.output);
  EXPECT_EQ(fresh.cameras, o_.cameras);
  EXPECT_EQ(fresh.ids, o_.ids);
  EXPECT_EQ(fresh.variant, o_.variant);
  EXPECT_EQ(fresh.batch, o_.batch);
  // And the text is a fixed point.
  EXPECT_EQ(reread.to_toml(), text);
}

TEST_F(ConfigTest, DoublesRoundTripBitForBit) {
  const std::vector<double> values = {0.0,
                                      -0.0,
                                      1.0,
                                      5e-5,
                                      1e-300,
                                      4.9406564584124654e-324 /* smallest subnormal */,
                                      std::numeric_limits<double>::max(),
                                      std::nextafter(1.0, 2.0),
                                      123456789012345678.0,
                                      std::numeric_limits<double>::infinity(),
                                      -std::numeric_limits<double>::infinity()};
  for (const double value : values) {
    o_.lr = value;
    Options fresh;
    Config reread;
    bind_all(reread, fresh);
    reread.load_string(config_.to_toml(), "resolved");
    EXPECT_EQ(std::signbit(fresh.lr), std::signbit(value)) << value;
    EXPECT_EQ(fresh.lr, value) << config_.to_toml();
  }
  o_.lr = std::nan("");
  Options fresh;
  Config reread;
  bind_all(reread, fresh);
  reread.load_string(config_.to_toml(), "resolved");
  EXPECT_TRUE(std::isnan(fresh.lr));
}

TEST_F(ConfigTest, ToTomlGroupsByFirstPartWithHelpComments) {
  Options o;
  Config config;
  config.bind("top", o.count, "a key with no table");
  config.bind("optim.lr", o.lr, "peak learning rate\nsecond help line");
  config.bind("data.loader.batch_size", o.batch, "samples");
  config.bind("optim.steps", o.steps, "steps");
  EXPECT_EQ(config.to_toml(),
            "# a key with no table\n"
            "top = 3\n"
            "\n"
            "[optim]\n"
            "# peak learning rate\n"
            "# second help line\n"
            "lr = 5e-05\n"
            "# steps\n"
            "steps = 6000\n"
            "\n"
            "[data]\n"
            "# samples\n"
            "loader.batch_size = 8\n");
  o.lr = 3;
  EXPECT_NE(config.to_toml().find("lr = 3.0\n"), std::string::npos);
}

TEST_F(ConfigTest, HelpListsKeyTypeDefaultAndHelp) {
  o_.lr = 1;  // help() shows the bind-time default, not the current value
  const std::string help = config_.help();
  std::vector<std::string> lines;
  for (size_t start = 0, end; (end = help.find('\n', start)) != std::string::npos; start = end + 1)
    lines.push_back(help.substr(start, end - start));
  ASSERT_EQ(lines.size(), 11u) << help;
  const auto columns = [&](const std::string& line) {  // whitespace-separated fields
    std::vector<std::string> fields;
    for (size_t i = 0; i < line.size();) {
      const size_t next = line.find("  ", i);
      fields.push_back(line.substr(i, next == std::string::npos ? next : next - i));
      if (next == std::string::npos) break;
      i = line.find_first_not_of(' ', next);
    }
    return fields;
  };
  EXPECT_EQ(columns(lines[4]), (std::vector<std::string>{"optim.lr", "double", "default 5e-05", "peak learning rate"}));
  EXPECT_EQ(columns(lines[9]), (std::vector<std::string>{"objective.variant", "one of baseline|full-token|fibertune",
                                                         "default \"fibertune\"", "objective variant"}));
  EXPECT_EQ(columns(lines[7]),
            (std::vector<std::string>{"data.camera_keys", "list of strings", "default [\"top\"]", "camera keys"}));
  // Columns line up: each field starts at the same offset on every line.
  const std::vector<std::string> helps = {
      "a switch",      "an int",      "optimiser steps", "the seed",          "peak learning rate",     "policy name",
      "run directory", "camera keys", "episode ids",     "objective variant", "samples per micro-batch"};
  for (size_t i = 0; i < lines.size(); ++i) {
    EXPECT_EQ(lines[i].find("default "), lines[0].find("default ")) << lines[i];
    EXPECT_EQ(lines[i].size() - helps[i].size(), lines[0].size() - helps[0].size()) << lines[i];
    EXPECT_EQ(lines[i].substr(0, config_.keys()[i].size() + 1), config_.keys()[i] + " ");
  }
}

TEST_F(ConfigTest, UnknownKeysNameSourceAndSuggest) {
  expect_error([&] { config_.load_string("[optim]\nlrr = 1e-4\n", "run.toml"); },
               {"run.toml:2", "unknown key 'optim.lrr'", "did you mean 'optim.lr'?"});
  expect_error([&] { config_.set("optim.lrr=1e-4"); },
               {"override 'optim.lrr=1e-4'", "unknown key 'optim.lrr'", "did you mean 'optim.lr'?"});
  expect_error([&] { config_.set("--tarin.steps=5"); }, {"override '--tarin.steps=5'", "did you mean 'train.steps'?"});
  // The same last part suggests a key far away in edits.
  expect_error([&] { config_.set("lr=1"); }, {"unknown key 'lr'", "did you mean 'optim.lr'?"});
  expect_error([&] { config_.set("completely.different=1"); }, {"unknown key 'completely.different'"});
  // An empty table that matches nothing is still an unknown key.
  expect_error([&] { config_.load_string("[optimm]\n", "t.toml"); }, {"t.toml:1", "unknown key 'optimm'"});
  // A table given a value.
  expect_error([&] { config_.load_string("optim = 5\n", "t.toml"); },
               {"t.toml:1", "key 'optim' is a table of settings (e.g. 'optim.lr')", "integer 5"});
  expect_error([&] { config_.set("data.loader=5"); }, {"'data.loader' is a table"});
  // A quoted key with a dot is one key part, not two.
  expect_error([&] { config_.load_string("\"optim.lr\" = 1\n", "q.toml"); },
               {"q.toml:1", "key part 'optim.lr'", "letters, digits"});
  EXPECT_EQ(o_.lr, 5e-5);
}

TEST_F(ConfigTest, FirstErrorInDocumentOrder) {
  // toml++ keeps tables in key order; the report must follow the file.
  expect_error([&] { config_.load_string("[train]\nzzz = 1\naaa = 2\n", "o.toml"); }, {"o.toml:2", "'train.zzz'"});
}

TEST_F(ConfigTest, TypeErrorsNameSourceKeyTypeAndValue) {
  expect_error([&] { config_.load_string("[optim]\nlr = \"fast\"\n", "run.toml"); },
               {"run.toml:2", "key 'optim.lr'", "expects a double", "got string \"fast\""});
  expect_error([&] { config_.load_string("train.steps = 1.5\n", "run.toml"); },
               {"run.toml:1", "key 'train.steps'", "expects an int64", "got float 1.5"});
  expect_error([&] { config_.load_string("train.count = 3000000000\n", "run.toml"); },
               {"key 'train.count'", "expects an int", "3000000000, out of range"});
  expect_error([&] { config_.load_string("train.seed = -1\n", "run.toml"); },
               {"key 'train.seed'", "expects a uint64", "negative"});
  expect_error([&] { config_.load_string("train.seed = \"12x\"\n", "run.toml"); },
               {"key 'train.seed'", "got string \"12x\""});
  expect_error([&] { config_.load_string("train.flag = 1\n", "run.toml"); },
               {"key 'train.flag'", "expects a bool", "got integer 1"});
  expect_error([&] { config_.load_string("train.output_dir = 3\n", "run.toml"); },
               {"key 'train.output_dir'", "expects a path", "got integer 3"});
  expect_error([&] { config_.load_string("data.camera_keys = \"top\"\n", "run.toml"); },
               {"key 'data.camera_keys'", "list of strings", "got string \"top\""});
  expect_error([&] { config_.load_string("data.camera_keys = [\"top\", 2]\n", "run.toml"); },
               {"key 'data.camera_keys'", "got integer 2 at index 1"});
  expect_error([&] { config_.load_string("data.episodes = [1, 2.5]\n", "run.toml"); },
               {"key 'data.episodes'", "list of int64", "got float 2.5 at index 1"});
  expect_error([&] { config_.load_string("optim.lr = { x = 1 }\n", "run.toml"); }, {"key 'optim.lr'", "got a table"});
  expect_error([&] { config_.set("optim.lr=fast"); },
               {"override 'optim.lr=fast'", "key 'optim.lr'", "expects a double", "got 'fast'"});
  expect_error([&] { config_.set("train.flag=yes"); }, {"expects a bool", "got 'yes'"});
  expect_error([&] { config_.set("train.steps=\"5\""); }, {"expects an int64", "got string \"5\""});
  expect_error([&] { config_.set("data.episodes=1,x"); }, {"key 'data.episodes'", "got 'x' in the list"});
  // Nothing was assigned by the failing sources.
  EXPECT_EQ(o_.lr, 5e-5);
  EXPECT_EQ(o_.steps, 6000);
  EXPECT_EQ(o_.ids, (std::vector<int64_t>{1, 2}));
}

TEST_F(ConfigTest, EnumsTakeOnlyTheirNames) {
  config_.set("objective.variant=\"full-token\"");
  EXPECT_EQ(o_.variant, Variant::kFullToken);
  config_.load_string("objective.variant = \"fibertune\"\n", "run.toml");
  EXPECT_EQ(o_.variant, Variant::kFiberTune);
  expect_error([&] { config_.set("objective.variant=fibertun"); },
               {"key 'objective.variant'", "one of baseline|full-token|fibertune", "got \"fibertun\"",
                "did you mean 'fibertune'?"});
  expect_error([&] { config_.load_string("objective.variant = 1\n", "run.toml"); }, {"run.toml:1", "got integer 1"});
  EXPECT_EQ(o_.variant, Variant::kFiberTune);
}

TEST_F(ConfigTest, MalformedTomlNamesFileAndLine) {
  const fs::path file = dir_ / "bad.toml";
  testing::write_bytes(file, "[optim]\nlr = 1e-4\nsteps = = 3\n");
  expect_error([&] { config_.load_file(file); }, {file.string() + ":3:", "malformed TOML"});
  expect_error([&] { config_.load_string("[optim\n", "inline text"); }, {"inline text:1:", "malformed TOML"});
  expect_error([&] { config_.load_string("optim.lr = 1\noptim.lr = 2\n", "dup.toml"); },
               {"dup.toml:2:", "malformed TOML"});
  expect_error([&] { config_.load_file(dir_ / "missing.toml"); }, {"missing.toml", "cannot open the config file"});
  expect_error([&] { config_.load_file(dir_); }, {dir_.string(), "is a directory"});
}

TEST_F(ConfigTest, NonAsciiTextOnlyInStringsAndComments) {
  // UTF-8 in strings (basic, literal, multi-line) and comments loads as written.
  config_.load_string(
      "# r\xc3\xa9glages\n[policy] # \xce\xb1\nname = \"caf\xc3\xa9 \xce\xa2\"\n"
      "[train]\noutput_dir = '/data/\xc3\xa9t\xc3\xa9'\n"
      "[data]\ncamera_keys = [\"\"\"\n\xc2\xa7 top\"\"\"]\n",
      "utf8.toml");
  EXPECT_EQ(o_.name, "caf\xc3\xa9 \xce\xa2");
  EXPECT_EQ(o_.output, fs::path("/data/\xc3\xa9t\xc3\xa9"));
  EXPECT_EQ(o_.cameras, (std::vector<std::string>{"\xc2\xa7 top"}));
  // Anywhere else it is malformed TOML, reported with its line before the parser sees it.
  expect_error([&] { config_.load_string("optim.lr = 1\ntrain.steps = -\xce\xa2\n", "u.toml"); },
               {"u.toml:2: malformed TOML", "non-ASCII character outside a string or comment"});
  expect_error([&] { config_.load_string("\xcc\xaa", "u.toml"); }, {"u.toml:1: malformed TOML"});
  // A line continuation before a non-ASCII character (toml++ 3.3 mishandles it when raw).
  config_.load_string("policy.name = \"\"\"\\\n  \xc2\xa7\"\"\"\n", "u.toml");
  EXPECT_EQ(o_.name, "\xc2\xa7");
  // Literal strings keep backslashes and quotes; up to two quotes may end a multi-line one.
  config_.load_string("policy.name = '''a\\b\"\xc3\xa9'''''\ntrain.output_dir = 'C:\\\xc3\xa9\"'\n", "u.toml");
  EXPECT_EQ(o_.name, "a\\b\"\xc3\xa9''");
  EXPECT_EQ(o_.output, fs::path("C:\\\xc3\xa9\""));
  config_.load_string("policy.name = \"\"\"q\xc3\xa9\"\"\"\"\"\n", "u.toml");
  EXPECT_EQ(o_.name, "q\xc3\xa9\"\"");
  // A malformed table header is reported, not asserted on (toml++ 3.3 asserts internally).
  expect_error([&] { config_.load_string("[= 1t", "h.toml"); }, {"h.toml", "malformed TOML"});
  expect_error([&] { config_.load_string("policy.name = \"a\xff\"\n", "u.toml"); },
               {"u.toml:1: malformed TOML", "not valid UTF-8"});
  // An override's bare word may be any UTF-8 text.
  config_.set("policy.name=\xce\xb1-\xce\xb2");
  EXPECT_EQ(o_.name, "\xce\xb1-\xce\xb2");
  expect_error([&] { config_.set("optim.lr=\xce\xb1"); }, {"expects a double", "got '\xce\xb1'"});
}

TEST_F(ConfigTest, MalformedOverrides) {
  expect_error([&] { config_.set("optim.lr"); }, {"override 'optim.lr'", "expected key=value"});
  expect_error([&] { config_.set("=3"); }, {"override '=3'", "malformed key ''"});
  expect_error([&] { config_.set("optim..lr=3"); }, {"malformed key 'optim..lr'"});
  expect_error([&] { config_.set("optim.lr="); }, {"expects a double", "got ''"});
  // A value that would smuggle in a second assignment is not one TOML value.
  // (The message stays on one line: the newline is shown escaped.)
  expect_error([&] { config_.set("optim.lr=1\ntrain.steps = 2"); },
               {"override 'optim.lr=1\\ntrain.steps = 2'", "expects a double"});
  EXPECT_EQ(o_.steps, 6000);
  // Text that to_toml() could not write back (TOML is UTF-8) is refused, shown escaped.
  expect_error([&] { config_.set("policy.name=caf\xe9"); }, {"override 'policy.name=caf\\xe9'", "not valid UTF-8"});
  expect_error([&] { config_.set("policy.name=\xed\xa0\x80"); }, {"not valid UTF-8"});  // a surrogate
  expect_error([&] { config_.set("policy.name=\xc0\xaf"); }, {"not valid UTF-8"});      // overlong '/'
  config_.set("policy.name=caf\xc3\xa9 \xf0\x9f\xa4\x96");
  EXPECT_EQ(o_.name, "caf\xc3\xa9 \xf0\x9f\xa4\x96");
}

TEST_F(ConfigTest, BadBindingsAreErrors) {
  Options o;
  Config config;
  config.bind("optim.lr", o.lr, "");
  expect_error([&] { config.bind("optim.lr", o.steps, ""); }, {"key 'optim.lr' is bound twice"});
  expect_error([&] { config.bind("optim", o.steps, ""); }, {"keys 'optim' and 'optim.lr' cannot both be bound"});
  expect_error([&] { config.bind("optim.lr.warm", o.steps, ""); },
               {"keys 'optim.lr' and 'optim.lr.warm' cannot both be bound"});
  expect_error([&] { config.bind("bad key", o.steps, ""); }, {"key 'bad key' is malformed"});
  expect_error([&] { config.bind("trailing.", o.steps, ""); }, {"key 'trailing.' is malformed"});
  // "optim.lrate" shares a prefix with "optim.lr" but is a different key.
  config.bind("optim.lrate", o.steps, "");
  EXPECT_EQ(config.keys(), (std::vector<std::string>{"optim.lr", "optim.lrate"}));
}

TEST_F(ConfigTest, MovedConfigKeepsItsBindings) {
  Config moved = std::move(config_);
  moved.set("optim.lr=9e-9");
  EXPECT_EQ(o_.lr, 9e-9);
  EXPECT_TRUE(moved.was_set("optim.lr"));
}

}  // namespace
}  // namespace fibertune
