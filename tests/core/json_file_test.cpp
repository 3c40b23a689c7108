#include "core/json_file.h"

#include <gtest/gtest.h>
#include <sys/stat.h>

#include <fstream>
#include <string>

#include "core/error.h"
#include "core/temp_dir.h"
#include "support/test_support.h"

namespace fibertune {
namespace {

using testing::error_of;  // tests/support/test_support.h

TEST(ParseJson, ParsesWithinTheLimits) {
  const auto j = parse_json(R"({"a": [1, {"b": "c"}]})", "x.json");
  EXPECT_EQ(j["a"][1]["b"], "c");
}

TEST(ParseJson, RefusesNestingDeeperThanTheLimitBeforeBuildingIt) {
  // 200k levels in 400 KB: deep enough to overflow the stack of a recursive reader.
  const std::string deep = std::string(200'000, '[') + std::string(200'000, ']');
  EXPECT_EQ(error_of([&] { parse_json(deep, "x.json"); }),
            "x.json: nests deeper than 64 levels (the json_max_depth limit; raise it with --limit json_max_depth=N)");
  const std::string at_limit = std::string(64, '[') + std::string(64, ']');
  EXPECT_NO_THROW(parse_json(at_limit, "x.json"));
  EXPECT_NE(error_of([&] { parse_json("[" + at_limit + "]", "x.json"); }), "(no fibertune::Error)");
}

TEST(ParseJson, NamesTheSyntaxError) {
  const auto e = error_of([] { parse_json(R"({"a": )", "meta/info.json"); });
  EXPECT_EQ(e.rfind("meta/info.json: not valid JSON: ", 0), 0u) << e;
}

TEST(ParseJson, RefusesDuplicateKeysOnlyWhenAsked) {
  const std::string text = R"({"w": {"k": 1, "k": 2}})";
  EXPECT_EQ(parse_json(text, "h")["w"]["k"], 2);  // nlohmann's behaviour: the last one wins
  JsonLimits strict;
  strict.reject_duplicate_keys = true;
  EXPECT_EQ(error_of([&] { parse_json(text, "h", strict); }), "h: duplicate key 'k'");
  EXPECT_NO_THROW(parse_json(R"({"a": {"k": 1}, "b": {"k": 2}})", "h", strict));  // per object
}

TEST(ParseJson, RefusesTextOverTheByteLimit) {
  JsonLimits small;
  small.max_bytes = 4;
  EXPECT_EQ(error_of([&] { parse_json("[1, 2]", "x", small); }), "x: 6 bytes, over the limit of 4");
}

TEST(ReadJsonFile, RefusesAFifoWithoutBlocking) {
  TempDir dir("fibertune-json");
  const auto fifo = dir.path() / "info.json";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  EXPECT_EQ(error_of([&] { read_json_file(fifo); }), fifo.string() + ": not a regular file");
  EXPECT_EQ(error_of([&] { read_json_file(dir.path()); }), dir.path().string() + ": not a regular file");
}

TEST(ReadJsonFile, RefusesAFileOverItsLimitBeforeReadingIt) {
  TempDir dir("fibertune-json");
  testing::write_bytes(dir.path() / "big.json", "[" + std::string(100, ' ') + "]");
  JsonLimits small;
  small.max_bytes = 50;
  EXPECT_EQ(error_of([&] { read_json_file(dir.path() / "big.json", small); }),
            (dir.path() / "big.json").string() + ": 102 bytes, over the limit of 50 for this file");
}

TEST(ReadJsonlFile, ReadsObjectsAndNamesTheBadLine) {
  TempDir dir("fibertune-json");
  testing::write_bytes(dir.path() / "e.jsonl", "{\"a\": 1}\n\n{\"a\": 2}\n");
  const auto rows = read_jsonl_file(dir.path() / "e.jsonl");
  ASSERT_EQ(rows.size(), 2u);
  EXPECT_EQ(rows[1]["a"], 2);
  testing::write_bytes(dir.path() / "bad.jsonl", "{\"a\": 1}\n[1]\n");
  EXPECT_EQ(error_of([&] { read_jsonl_file(dir.path() / "bad.jsonl"); }),
            (dir.path() / "bad.jsonl").string() + ": line 2: expected a JSON object");
  testing::write_bytes(dir.path() / "deep.jsonl", "{\"a\": " + std::string(100, '[') + std::string(100, ']') + "}\n");
  EXPECT_EQ(
      error_of([&] { read_jsonl_file(dir.path() / "deep.jsonl"); }),
      (dir.path() / "deep.jsonl").string() +
          ": line 1: nests deeper than 64 levels (the json_max_depth limit; raise it with --limit json_max_depth=N)");
}

}  // namespace
}  // namespace fibertune
