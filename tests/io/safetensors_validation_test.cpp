// Malformed files, crafted byte by byte: each must fail File::open with one line that names the
// file and the offending tensor or field.
#include <gtest/gtest.h>

#include "core/error.h"
#include "io/safetensors.h"
#include "support/test_support.h"

namespace fibertune::safetensors {
namespace {

using fibertune::testing::raw_file;
using fibertune::testing::TempDirTest;
using fibertune::testing::write_bytes;

struct MalformedCase {
  std::string name;
  std::string bytes;
  std::vector<std::string> expected;  // substrings of the message, besides the file name
};

// Keeps ctest's listing readable: the test name already says which case it is.
void PrintTo(const MalformedCase& c, std::ostream* os) { *os << c.name; }

// One valid F32 [2] entry for `name` at [begin, begin + 8).
std::string entry(const std::string& name, int begin) {
  return "\"" + name + "\": {\"dtype\": \"F32\", \"shape\": [2], \"data_offsets\": [" + std::to_string(begin) + ", " +
         std::to_string(begin + 8) + "]}";
}

// A JSON object of the given "key": value members.
std::string object(std::initializer_list<std::string> members) {
  std::string text = "{";
  for (const auto& member : members) text += (text.size() > 1 ? ", " : "") + member;
  return text + "}";
}

// A header holding one tensor 'w' whose fields are `fields`, over 16 data bytes.
std::string with_w(const std::string& fields) { return raw_file("{\"w\": {" + fields + "}}", std::string(16, '\0')); }

const std::string kShape = "\"shape\": [2]";
const std::string kOffsets = "\"data_offsets\": [0, 8]";
const std::string kDtype = "\"dtype\": \"F32\"";

std::vector<MalformedCase> malformed_cases() {
  return {
      {"Empty", "", {"0 bytes, too short"}},
      {"ShorterThanLength", "abc", {"3 bytes, too short"}},
      {"ZeroHeaderLength", raw_file("{}", "", 0), {"header length is 0"}},
      {"HeaderOverLimit", raw_file("{}", "", 100'000'001), {"header length 100000001 exceeds"}},
      {"HeaderPastEnd", raw_file("{}", "", 3), {"header length 3 runs past the end"}},
      {"HugeHeaderLength", raw_file("{}", "", ~uint64_t{0}), {"exceeds the limit"}},
      {"InvalidJson", raw_file("{\"w\": "), {"header: not valid JSON"}},
      {"InvalidUtf8", raw_file("{\"w\xff\": {}}"), {"header: not valid JSON"}},
      {"NotAnObject", raw_file("[1, 2]"), {"header is a JSON array, not an object"}},
      {"EntryNotAnObject", raw_file("{\"w\": 3}"), {"tensor 'w'", "entry must be an object"}},
      {"ControlCharacterInName", raw_file(R"({"a\nb": 3})"), {R"(tensor 'a\x0ab')"}},
      {"MissingDtype", with_w(kShape + ", " + kOffsets), {"tensor 'w'", "missing field 'dtype'"}},
      {"DtypeNotString",
       with_w("\"dtype\": 4, " + kShape + ", " + kOffsets),
       {"tensor 'w'", "\"dtype\" must be a string"}},
      {"UnknownDtype",
       with_w("\"dtype\": \"F128\", " + kShape + ", " + kOffsets),
       {"tensor 'w'", "unknown dtype 'F128'"}},
      {"MissingShape", with_w(kDtype + ", " + kOffsets), {"tensor 'w'", "missing field 'shape'"}},
      {"ShapeNotArray", with_w(kDtype + ", \"shape\": 2, " + kOffsets), {"tensor 'w'", "\"shape\" must be an array"}},
      {"ShapeFloat",
       with_w(kDtype + ", \"shape\": [2.0], " + kOffsets),
       {"tensor 'w'", "\"shape\" must be an array of integers"}},
      {"NegativeDim", with_w(kDtype + ", \"shape\": [-2], " + kOffsets), {"tensor 'w'", "negative dimension -2"}},
      {"DimOverflowsInt64",
       with_w(kDtype + ", \"shape\": [9223372036854775808], " + kOffsets),
       {"tensor 'w'", "dimension 9223372036854775808 overflows int64"}},
      {"NumelOverflows",
       with_w(kDtype + ", \"shape\": [4294967296, 4294967296], " + kOffsets),
       {"tensor 'w'", "overflows"}},
      {"ByteSizeOverflows",
       with_w(kDtype + ", \"shape\": [4611686018427387904], " + kOffsets),
       {"tensor 'w'", "overflows a 64-bit byte count"}},
      {"MissingOffsets", with_w(kDtype + ", " + kShape), {"tensor 'w'", "missing field 'data_offsets'"}},
      {"OffsetsNotPair",
       with_w(kDtype + ", " + kShape + ", \"data_offsets\": [0, 4, 8]"),
       {"tensor 'w'", "\"data_offsets\" must be [begin, end]"}},
      {"OffsetsNegative",
       with_w(kDtype + ", " + kShape + ", \"data_offsets\": [-8, 0]"),
       {"tensor 'w'", "\"data_offsets\" must be [begin, end]"}},
      {"OffsetsNotNumbers",
       with_w(kDtype + ", " + kShape + ", \"data_offsets\": \"0-8\""),
       {"tensor 'w'", "\"data_offsets\" must be [begin, end]"}},
      {"BeginAfterEnd",
       with_w(kDtype + ", " + kShape + ", \"data_offsets\": [8, 0]"),
       {"tensor 'w'", "have begin after end"}},
      {"EndBeyondData",
       with_w(kDtype + ", " + kShape + ", \"data_offsets\": [12, 20]"),
       {"tensor 'w'", "end 20 is beyond the data section (16 bytes)"}},
      {"ByteSizeMismatch",
       with_w(kDtype + ", " + kShape + ", \"data_offsets\": [0, 4]"),
       {"tensor 'w'", "span 4 bytes but shape [2] of F32 needs 8"}},
      {"Overlap",
       raw_file(object({entry("a", 0), entry("b", 4)}), std::string(12, '\0')),
       {"tensors 'a' and 'b' overlap"}},
      {"DuplicateName", raw_file(object({entry("w", 0), entry("w", 8)}), std::string(16, '\0')), {"duplicate key 'w'"}},
      {"MetadataNotObject", raw_file("{\"__metadata__\": [\"a\"]}"), {"\"__metadata__\" must be an object"}},
      {"MetadataValueNotString",
       raw_file("{\"__metadata__\": {\"k\": 1}}"),
       {"__metadata__ value of 'k' must be a string"}},
      {"MetadataDuplicateKey", raw_file("{\"__metadata__\": {\"k\": \"1\", \"k\": \"2\"}}"), {"duplicate key 'k'"}},
      {"DuplicateFieldInEntry",
       with_w(kDtype + ", " + kDtype + ", " + kShape + ", " + kOffsets),
       {"duplicate key 'dtype'"}},
      {"NestedTooDeep",
       raw_file("{\"w\": " + std::string(100, '[') + std::string(100, ']') + "}"),
       {"nests deeper than"}},
  };
}

class MalformedFileTest : public TempDirTest, public ::testing::WithParamInterface<MalformedCase> {};

TEST_P(MalformedFileTest, FailsWithOneLineNamingFileAndCulprit) {
  const auto path = dir_ / (GetParam().name + ".safetensors");
  write_bytes(path, GetParam().bytes);
  try {
    File::open(path);
    FAIL() << "expected an error";
  } catch (const Error& e) {
    const std::string message = e.what();
    EXPECT_EQ(message.rfind(path.string() + ": ", 0), 0u) << message;
    EXPECT_EQ(message.find('\n'), std::string::npos) << message;
    for (const auto& part : GetParam().expected) {
      EXPECT_NE(message.find(part), std::string::npos) << "missing '" << part << "' in: " << message;
    }
  }
}

INSTANTIATE_TEST_SUITE_P(Header, MalformedFileTest, ::testing::ValuesIn(malformed_cases()),
                         [](const auto& info) { return info.param.name; });

class HeaderEdgeCaseTest : public TempDirTest {};

TEST_F(HeaderEdgeCaseTest, AcceptsWhatTheFormatAllows) {
  // Empty tensors anywhere (even inside another tensor's range), trailing header spaces, an
  // unordered header, unknown entry fields and trailing bytes after the last tensor.
  const std::string header =
      object({entry("b", 8), entry("a", 0), R"("e": {"dtype": "I64", "shape": [3, 0], "data_offsets": [4, 4], "x": 1})",
              R"("s": {"dtype": "BOOL", "shape": [0], "data_offsets": [17, 17]})"}) +
      "   ";
  write_bytes(dir_ / "ok.safetensors", raw_file(header, std::string(17, '\1')));
  const File file = File::open(dir_ / "ok.safetensors");
  ASSERT_EQ(file.tensors().size(), 4u);
  EXPECT_EQ(file.tensors()[0].name, "a");
  EXPECT_EQ(file.tensors()[1].name, "e");
  EXPECT_EQ(file.tensors()[2].name, "b");
  EXPECT_EQ(file.bytes(file.at("e")).size(), 0u);
  EXPECT_EQ(file.at("s").numel(), 0);
  EXPECT_EQ(file.data_offset(), 8 + header.size());
}

TEST_F(HeaderEdgeCaseTest, EmptyHeaderObjectIsAnEmptyFile) {
  write_bytes(dir_ / "empty.safetensors", raw_file("{}"));
  const File file = File::open(dir_ / "empty.safetensors");
  EXPECT_TRUE(file.tensors().empty());
  EXPECT_TRUE(file.metadata().empty());
}

TEST_F(HeaderEdgeCaseTest, MissingFileAndDirectoryAreClearErrors) {
  const auto expect_error = [](const std::filesystem::path& path, const std::string& part) {
    try {
      File::open(path);
      FAIL() << "expected an error";
    } catch (const Error& e) {
      const std::string message = e.what();
      EXPECT_EQ(message.rfind(path.string() + ": ", 0), 0u) << message;
      EXPECT_NE(message.find(part), std::string::npos) << message;
    }
  };
  expect_error(dir_ / "absent.safetensors", "cannot open");
  expect_error(dir_, "not a regular file");
}

TEST(ParseHeaderTest, LabelsErrorsWithTheGivenName) {
  const std::string bytes = raw_file("{\"w\": 1}");
  try {
    parse_header(std::as_bytes(std::span(bytes)), "memory:input");
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()).rfind("memory:input: tensor 'w'", 0), 0u) << e.what();
  }
}

}  // namespace
}  // namespace fibertune::safetensors
