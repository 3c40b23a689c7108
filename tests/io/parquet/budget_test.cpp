// Memory bombs: small files whose pages, footers or schemas declare far more decoded data than
// they hold. Each must be refused before that memory is allocated, with one line naming the
// file, what was over and the limit; legitimate files must still read under tight limits.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "core/limits.h"
#include "io/parquet/budget.h"
#include "io/parquet/compression.h"
#include "io/parquet/metadata.h"
#include "io/parquet/reader.h"
#include "io/parquet/rle.h"
#include "io/parquet/thrift_compact.h"
#include "io/parquet/writer.h"
#include "parquet_test_support.h"
#include "support/test_support.h"

namespace fibertune::parquet {
namespace {

using fibertune::testing::TempDirTest;
using fibertune::testing::write_bytes;

constexpr uint64_t kDefaultFloor = uint64_t{256} << 20;
const std::string kOverDefaultFloor = "over the decode budget of 268435456 bytes for a file of ";
const std::string kFloorHint = "(the decode_floor_bytes limit; raise it with --limit decode_floor_bytes=N)";

void put_varint(std::string& out, uint64_t value) {
  while (value >= 0x80) {
    out.push_back(static_cast<char>((value & 0x7f) | 0x80));
    value >>= 7;
  }
  out.push_back(static_cast<char>(value));
}

uint64_t zigzag(int64_t v) { return (static_cast<uint64_t>(v) << 1) ^ static_cast<uint64_t>(v >> 63); }

std::string le32(uint32_t v) { return {reinterpret_cast<const char*>(&v), 4}; }

// One RLE run of `count` copies of a value of at most 8 bits. ref: Encodings.md, RLE hybrid
std::string rle_run(uint64_t count, uint8_t value) {
  std::string out;
  put_varint(out, count << 1);
  out.push_back(static_cast<char>(value));
  return out;
}

// DELTA_BINARY_PACKED in blocks of 128 values, 4 miniblocks of 32. ref: Encodings.md
std::string delta_binary_packed(const std::vector<int64_t>& v) {
  std::string out;
  put_varint(out, 128);
  put_varint(out, 4);
  put_varint(out, v.size());
  put_varint(out, zigzag(v.empty() ? 0 : v[0]));
  for (size_t start = 1; start < v.size(); start += 128) {
    std::vector<int64_t> deltas;
    for (size_t i = start; i < std::min(v.size(), start + 128); ++i) deltas.push_back(v[i] - v[i - 1]);
    const int64_t min = *std::min_element(deltas.begin(), deltas.end());
    put_varint(out, zigzag(min));
    std::string widths, bodies;
    for (size_t m = 0; m < 4; ++m) {
      uint64_t max = 0;
      for (size_t k = 32 * m; k < std::min(deltas.size(), 32 * m + 32); ++k)
        max = std::max<uint64_t>(max, deltas[k] - min);
      const int width = bit_width_for(max);
      widths.push_back(static_cast<char>(width));
      std::string bits(static_cast<size_t>(4 * width), '\0');  // 32 values of `width` bits
      for (size_t k = 32 * m; k < std::min(deltas.size(), 32 * m + 32); ++k) {
        const auto packed = static_cast<uint64_t>(deltas[k] - min);
        for (int b = 0; b < width; ++b) {
          const size_t bit = (k - 32 * m) * static_cast<size_t>(width) + static_cast<size_t>(b);
          if ((packed >> b) & 1) bits[bit / 8] = static_cast<char>(bits[bit / 8] | (1 << (bit % 8)));
        }
      }
      bodies += bits;
    }
    out += widths + bodies;
  }
  return out;
}

PageHeader data_page(int32_t num_values, Encoding encoding) {
  PageHeader h;
  h.type = PageType::kDataPage;
  h.data_page = DataPageHeader{.num_values = num_values, .encoding = encoding};
  return h;
}

// A data page v2 of a required column: no levels, values compressed.
PageHeader data_page_v2(int32_t num_values, Encoding encoding) {
  PageHeader h;
  h.type = PageType::kDataPageV2;
  h.data_page_v2 = DataPageHeaderV2{.num_values = num_values, .num_rows = num_values, .encoding = encoding};
  return h;
}

PageHeader dictionary_page(int32_t num_values) {
  PageHeader h;
  h.type = PageType::kDictionaryPage;
  h.dictionary_page = DictionaryPageHeader{.num_values = num_values, .encoding = Encoding::kPlain};
  return h;
}

// The page's header, its sizes set from `body` unless `declared` overrides the uncompressed one,
// then `body`.
std::string page(PageHeader header, const std::string& body, std::optional<int32_t> declared = std::nullopt) {
  header.compressed_page_size = static_cast<int32_t>(body.size());
  header.uncompressed_page_size = declared.value_or(static_cast<int32_t>(body.size()));
  return encode_page_header(header) + body;
}

// `footer` closed by its length and the magic.
std::string footer_tail(const std::string& footer) {
  return footer + le32(static_cast<uint32_t>(footer.size())) + "PAR1";
}

struct OneColumn {
  ValueType type = ValueType::kInt64;
  bool optional = false;
  Codec codec = Codec::kUncompressed;
  int64_t rows = 0;
  std::optional<int64_t> num_values = std::nullopt;  // the column chunk's; `rows` when absent
};

// A file of one column "x" and one row group, whose column chunk is `pages`.
std::string one_column_file(const OneColumn& c, const std::string& pages) {
  SchemaBuilder schema;
  schema.column("x", c.type, c.optional);
  FileMetaData m;
  m.schema = schema.elements();
  m.num_rows = c.rows;
  ColumnMetaData meta;
  meta.type = *m.schema[1].type;
  meta.path_in_schema = {"x"};
  meta.codec = c.codec;
  meta.num_values = c.num_values.value_or(c.rows);
  meta.total_compressed_size = static_cast<int64_t>(pages.size());
  meta.data_page_offset = 4;
  RowGroup group;
  group.columns.push_back(ColumnChunk{4, meta});
  group.num_rows = c.rows;
  m.row_groups.push_back(group);
  return "PAR1" + pages + footer_tail(encode_file_metadata(m));
}

// A footer-only file whose schema is `elements`.
std::string schema_file(std::vector<SchemaElement> elements) {
  FileMetaData m;
  m.schema = std::move(elements);
  return "PAR1" + footer_tail(encode_file_metadata(m));
}

SchemaElement group_element(std::string name, int32_t children) {
  SchemaElement e;
  e.name = std::move(name);
  e.num_children = children;
  return e;
}

SchemaElement leaf_element(std::string name) {
  SchemaElement e;
  e.name = std::move(name);
  e.type = PhysicalType::kInt64;
  e.repetition = Repetition::kRequired;
  return e;
}

class Budgets : public TempDirTest {
 protected:
  // Writes `bytes`, opens the file and reads column "x" when it has one; expects one error line
  // naming the file and containing every one of `parts`.
  void expect_refused(const std::string& bytes, const std::vector<std::string>& parts) {
    const auto file = write(bytes);
    fibertune::testing::expect_error(
        [&] {
          const Reader reader = Reader::open(file);
          if (reader.has_column("x")) reader.read_column("x");
        },
        with_file(parts, file));
  }

  std::filesystem::path write(const std::string& bytes) {
    const auto file = dir_ / "bomb.parquet";
    write_bytes(file, bytes);
    return file;
  }

  static std::vector<std::string> with_file(std::vector<std::string> parts, const std::filesystem::path& file) {
    parts.insert(parts.begin(), "parquet: " + file.string() + ": ");
    return parts;
  }
};

// ---- pages -------------------------------------------------------------------------------------

TEST_F(Budgets, DictionaryStringRepeatedByRle) {
  // One 1000-byte entry, then one RLE run of ten million indices: 1 KB of file, 10 GB of strings.
  const std::string entry(1000, 'a');
  const int32_t n = 10'000'000;
  const std::string pages = page(dictionary_page(1), le32(1000) + entry) +
                            page(data_page(n, Encoding::kRleDictionary), "\x01" + rle_run(n, 0));
  expect_refused(one_column_file({.type = ValueType::kString, .rows = n}, pages),
                 {"column 'x' row group 0: page at chunk offset ", ": copying dictionary values needs ",
                  kOverDefaultFloor, kFloorHint});
}

TEST_F(Budgets, DeltaBinaryPackedZeroWidthBlocks) {
  // Blocks of 2^20 values whose 32 miniblocks have bit width 0: 33 bytes per million values.
  const int64_t n = 100 * (int64_t{1} << 20);
  std::string body;
  put_varint(body, uint64_t{1} << 20);
  put_varint(body, 32);
  put_varint(body, static_cast<uint64_t>(n));
  put_varint(body, 0);
  for (int block = 0; block < 100; ++block) body += std::string(33, '\0');
  const auto count = static_cast<int32_t>(n);
  expect_refused(one_column_file({.rows = n}, page(data_page(count, Encoding::kDeltaBinaryPacked), body)),
                 {"page at chunk offset 0: decoding DELTA_BINARY_PACKED values (104857600 x 16 bytes) needs 1677721600 "
                  "more bytes, ",
                  kOverDefaultFloor});
}

TEST_F(Budgets, DeltaByteArrayPrefixesRepeatThePreviousValue) {
  // The first value is 1000 bytes; every later one shares all of it as its prefix and adds
  // nothing, so each costs no bytes of page but 1000 decoded.
  const size_t n = 1'000'000;
  std::vector<int64_t> prefixes(n, 1000), suffixes(n, 0);
  prefixes[0] = 0;
  suffixes[0] = 1000;
  const std::string body = delta_binary_packed(prefixes) + delta_binary_packed(suffixes) + std::string(1000, 'b');
  const auto count = static_cast<int32_t>(n);
  expect_refused(one_column_file({.type = ValueType::kBinary, .rows = count},
                                 page(data_page(count, Encoding::kDeltaByteArray), body)),
                 {"page at chunk offset 0: decoding DELTA_BYTE_ARRAY values needs ", kOverDefaultFloor});
}

TEST_F(Budgets, RunOfNullStrings) {
  // Twenty million definition levels of 0 take 5 bytes; each null is still a std::string slot.
  const int32_t n = 20'000'000;
  const std::string levels = rle_run(n, 0);
  const std::string body = le32(static_cast<uint32_t>(levels.size())) + levels;
  expect_refused(one_column_file({.type = ValueType::kString, .optional = true, .rows = n},
                                 page(data_page(n, Encoding::kPlain), body)),
                 {"column 'x' row group 0: assembling values (20000000 x 33 bytes) needs ", kOverDefaultFloor});
}

TEST_F(Budgets, PageValuesBeyondTheChunkOrTheRowGroup) {
  const std::string body(8000, '\0');  // 1000 PLAIN INT64 values
  const std::string pages = page(data_page(1000, Encoding::kPlain), body);
  expect_refused(one_column_file({.rows = 10}, pages),
                 {"column 'x' row group 0: page at chunk offset 0: page declares 1000 values, more than the 10 left in "
                  "the column chunk"});
  expect_refused(one_column_file({.rows = 10, .num_values = 1000}, pages),
                 {"page declares 1000 values, so its column chunk holds 1000 values for 10 rows"});
}

// ---- compressed pages --------------------------------------------------------------------------

std::vector<Codec> streaming_codecs() {
  std::vector<Codec> codecs;
  for (const Codec c : {Codec::kGzip, Codec::kZstd}) {
    if (codec_available(c)) codecs.push_back(c);
  }
  return codecs;
}

TEST_F(Budgets, DeclaredUncompressedSizeIsChargedFirst) {
  // 1000 INT64 values compressed, in a page (v1 or v2) that declares 2 GB of them.
  for (const Codec codec : {Codec::kGzip, Codec::kZstd, Codec::kSnappy}) {
    if (!codec_available(codec)) continue;
    SCOPED_TRACE(to_string(codec));
    const std::string body = compress(codec, std::string(8000, '\0'));
    for (const PageHeader& header : {data_page(1000, Encoding::kPlain), data_page_v2(1000, Encoding::kPlain)}) {
      expect_refused(one_column_file({.codec = codec, .rows = 1000}, page(header, body, 2'000'000'000)),
                     {"page at chunk offset 0: decompressing a " + to_string(codec) +
                          " page to its declared 2000000000 bytes needs 2000000000 more bytes, ",
                      kOverDefaultFloor, kFloorHint});
    }
  }
}

TEST_F(Budgets, StreamsThatEndShortOfOrBeyondTheDeclaredSize) {
  for (const Codec codec : streaming_codecs()) {
    SCOPED_TRACE(to_string(codec));
    const std::string name = to_string(codec);
    const std::string body = compress(codec, std::string(8000, '\0'));
    // Within the budget, so only the stream's own end can show the lie.
    expect_refused(
        one_column_file({.codec = codec, .rows = 1000}, page(data_page(1000, Encoding::kPlain), body, 100'000'000)),
        {"page at chunk offset 0: " + name + " data expands to 8000 bytes, not 100000000"});
    expect_refused(one_column_file({.codec = codec, .rows = 10}, page(data_page(10, Encoding::kPlain), body, 80)),
                   {"page at chunk offset 0: " + name + " data expands to more than 80 bytes"});
  }
}

TEST_F(Budgets, SnappyLengthHeaderBeyondItsData) {
  if (!codec_available(Codec::kSnappy)) GTEST_SKIP() << "built without libsnappy";
  std::string body;
  put_varint(body, 100'000'000);
  body += std::string(12, '\0');
  expect_refused(one_column_file({.codec = Codec::kSnappy, .rows = 1000},
                                 page(data_page(1000, Encoding::kPlain), body, 100'000'000)),
                 {"SNAPPY data of 16 bytes cannot expand to the 100000000 bytes its header declares"});
}

// ---- footers and schemas -----------------------------------------------------------------------

TEST_F(Budgets, TooManySchemaElements) {
  std::vector<SchemaElement> elements{group_element("schema", 70'000)};
  for (int i = 0; i < 70'000; ++i) elements.push_back(leaf_element("c"));
  expect_refused(
      schema_file(elements),
      {"footer: schema declares 70001 elements, more than the 65536 allowed (the parquet_max_schema_elements "
       "limit; raise it with --limit parquet_max_schema_elements=N)"});
}

std::vector<SchemaElement> nested(int depth) {
  std::vector<SchemaElement> elements{group_element("schema", 1)};
  for (int i = 0; i < depth - 1; ++i) elements.push_back(group_element("g", 1));
  elements.push_back(leaf_element("leaf"));
  return elements;
}

TEST_F(Budgets, SchemaNestingDepthAndRaisingIt) {
  const std::string bytes = schema_file(nested(70));
  expect_refused(bytes, {"footer: schema is nested deeper than 64 levels (the parquet_max_schema_depth limit; raise "
                         "it with --limit parquet_max_schema_depth=N)"});
  ScopedLimits deeper;
  deeper->parquet_max_schema_depth = 70;
  const Reader reader = Reader::open(write(bytes));
  ASSERT_EQ(reader.schema().size(), 1u);
  EXPECT_EQ(reader.schema()[0].schema_path.size(), 70u);
}

TEST_F(Budgets, LongGroupNameCopiedIntoEveryLeaf) {
  // 64 KiB of group name and 5000 leaves: 120 KB of footer, 650 MB of column paths. A lower
  // floor keeps the test quick: the budget lets the copies run up to it before refusing.
  ScopedLimits floor;
  floor->decode_floor_bytes = 16777216;
  std::vector<SchemaElement> elements{group_element("schema", 1), group_element(std::string(65536, 'g'), 5000)};
  for (int i = 0; i < 5000; ++i) elements.push_back(leaf_element("c"));
  expect_refused(schema_file(elements),
                 {"footer: copying the names of a schema column needs 131220 more bytes, over the decode budget of "
                  "16777216 bytes"});
}

TEST_F(Budgets, EmptyColumnChunkStructs) {
  // Eight million one-byte ColumnChunk structs: 8 MB of footer, each hundreds of bytes decoded.
  const uint32_t n = 8'000'000;
  thrift::Encoder e;
  e.begin_struct();
  e.field_list(2, thrift::kStruct, 2);
  e.begin_struct();
  e.field_binary(4, "schema");
  e.field_i32(5, 1);
  e.end_struct();
  e.begin_struct();
  e.field_i32(1, static_cast<int32_t>(PhysicalType::kInt64));
  e.field_binary(4, "x");
  e.end_struct();
  e.field_i64(3, 0);
  e.field_list(4, thrift::kStruct, 1);
  e.begin_struct();
  e.field_list(1, thrift::kStruct, n);
  for (uint32_t i = 0; i < n; ++i) {
    e.begin_struct();
    e.end_struct();
  }
  e.field_i64(3, 0);
  e.end_struct();
  e.end_struct();
  const std::string sized = "(" + std::to_string(n) + " x " + std::to_string(sizeof(ColumnChunk)) + " bytes) needs ";
  // 8 MB of file: 64 times its size, not the floor, sets the allowance.
  expect_refused("PAR1" + footer_tail(e.bytes()),
                 {"footer: decoding column chunks " + sized, "(the decode_max_ratio limit; raise it with"});
}

TEST_F(Budgets, ThriftListLongerThanTheFooter) {
  thrift::Encoder e;
  e.begin_struct();
  e.field_list(2, thrift::kStruct, 1'000'000);
  expect_refused("PAR1" + footer_tail(e.bytes()), {"footer: thrift: list of 1000000 elements", "bytes left"});
}

TEST(Budget, CountTimesWidthThatOverflowsIsRefused) {
  Budget budget("f.parquet", 10);
  budget.at("column 'x' row group 0");
  fibertune::testing::expect_error(
      [&] { budget.take(std::numeric_limits<uint64_t>::max() / 2, 3, "decoding values"); },
      {"parquet: f.parquet: column 'x' row group 0: decoding values (9223372036854775807 x 3 "
       "bytes) overflows 64 bits"});
}

// ---- legitimate files --------------------------------------------------------------------------

TEST_F(Budgets, LerobotTableReadsWithinSixteenTimesItsSize) {
  const auto file = dir_ / "table.parquet";
  parquet::testing::write_lerobot(file, WriterOptions{}, 4, 2500);
  const auto size = std::filesystem::file_size(file);
  {
    ScopedLimits tight;
    tight->decode_floor_bytes = 1;
    tight->decode_max_ratio = 16;
    const Reader reader = Reader::open(file);
    for (const ColumnDescriptor& c : reader.schema()) EXPECT_EQ(reader.read_column(c.path).num_rows, 10'000) << c.path;
    EXPECT_EQ(reader.read_column("index").get<int64_t>()[9'999], 9'999);
  }
  ScopedLimits tighter;
  tighter->decode_floor_bytes = 1;
  tighter->decode_max_ratio = 1;
  fibertune::testing::expect_error(
      [&] {
        const Reader reader = Reader::open(file);
        for (const ColumnDescriptor& c : reader.schema()) reader.read_column(c.path);
      },
      {"parquet: " + file.string() + ": column '", "over the decode budget of " + std::to_string(size) +
                                                       " bytes for a file of " + std::to_string(size) + " bytes"});
}

TEST_F(Budgets, RaisingTheFloorLetsAConstantColumnThrough) {
  // Two million rows of one dictionary entry: 100 bytes of file, about 40 MB decoded.
  const int32_t n = 2'000'000;
  const std::string pages = page(dictionary_page(1), std::string("\x07\0\0\0\0\0\0\0", 8)) +
                            page(data_page(n, Encoding::kRleDictionary), "\x01" + rle_run(n, 0));
  const auto file = write(one_column_file({.rows = n}, pages));
  {
    ScopedLimits low;
    low->decode_floor_bytes = 16777216;
    fibertune::testing::expect_error([&] { Reader::open(file).read_column("x"); },
                                     {"over the decode budget of 16777216 bytes", kFloorHint});
  }
  {
    ScopedLimits raised;
    raised->decode_floor_bytes = 67108864;
    const auto values = Reader::open(file).read_column("x").get<int64_t>();
    ASSERT_EQ(values.size(), static_cast<size_t>(n));
    EXPECT_TRUE(std::all_of(values.begin(), values.end(), [](int64_t v) { return v == 7; }));
  }
  EXPECT_EQ(limits().decode_floor_bytes, kDefaultFloor);
  const auto values = Reader::open(file).read_column("x").get<int64_t>();  // the default floor covers it
  EXPECT_EQ(values.size(), static_cast<size_t>(n));
}

}  // namespace
}  // namespace fibertune::parquet
