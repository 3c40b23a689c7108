// Malformed files: each fails with one fibertune::Error line naming the file (and the column,
// row group or page where the fault lies), never a crash.
#include <gtest/gtest.h>

#include <cstring>
#include <functional>
#include <string>

#include "io/parquet/metadata.h"
#include "io/parquet/reader.h"
#include "parquet_test_support.h"
#include "support/test_support.h"

namespace fibertune::parquet {
namespace {

using fibertune::testing::read_bytes;
using fibertune::testing::TempDirTest;
using fibertune::testing::write_bytes;

std::span<const uint8_t> span_of(const std::string& s) {
  return {reinterpret_cast<const uint8_t*>(s.data()), s.size()};
}

class BadInput : public TempDirTest {
 protected:
  void SetUp() override {
    TempDirTest::SetUp();
    WriterOptions options;
    options.compression = Codec::kUncompressed;
    parquet::testing::write_lerobot(dir_ / "good.parquet", options, 2, 10);
    good_ = read_bytes(dir_ / "good.parquet");
  }

  uint32_t footer_length() const {
    uint32_t length = 0;
    std::memcpy(&length, good_.data() + good_.size() - 8, 4);
    return length;
  }

  FileMetaData footer() const {
    return decode_file_metadata(span_of(good_).subspan(good_.size() - 8 - footer_length(), footer_length()));
  }

  // The good file with its footer replaced by `edit(footer)`.
  std::string with_footer(const std::function<void(FileMetaData&)>& edit) const {
    FileMetaData metadata = footer();
    edit(metadata);
    std::string bytes = good_.substr(0, good_.size() - 8 - footer_length());
    const std::string encoded = encode_file_metadata(metadata);
    const auto length = static_cast<uint32_t>(encoded.size());
    bytes += encoded;
    bytes.append(reinterpret_cast<const char*>(&length), 4);
    bytes += "PAR1";
    return bytes;
  }

  // Expects opening `bytes` (and reading `column` when given) to fail with one line that names
  // the file and contains `needle`.
  void expect_error(const std::string& bytes, const std::string& needle, const std::string& column = "") {
    const auto file = dir_ / "bad.parquet";
    write_bytes(file, bytes);
    try {
      const Reader reader = Reader::open(file);
      if (!column.empty()) reader.read_column(column);
      FAIL() << "expected an error containing '" << needle << "'";
    } catch (const Error& e) {
      const std::string message = e.what();
      EXPECT_NE(message.find(file.string()), std::string::npos) << message;
      EXPECT_NE(message.find(needle), std::string::npos) << message;
      EXPECT_EQ(message.find('\n'), std::string::npos) << message;
    }
  }

  std::string good_;
};

TEST_F(BadInput, ShortTruncatedAndBadMagic) {
  expect_error("PAR1", "too short");
  expect_error(good_.substr(0, good_.size() - 3), "missing PAR1 magic at the end");
  std::string bad = good_;
  bad[0] = 'X';
  expect_error(bad, "missing PAR1 magic at the start");
}

TEST_F(BadInput, FooterLengthOutOfBounds) {
  std::string bad = good_;
  const uint32_t huge = 0x7fffffff;
  std::memcpy(bad.data() + bad.size() - 8, &huge, 4);
  expect_error(bad, "footer length 2147483647 exceeds");
}

TEST_F(BadInput, CorruptFooterThrift) {
  std::string bad = good_;
  std::memset(bad.data() + bad.size() - 8 - footer_length(), 0xff, footer_length());
  expect_error(bad, "footer: thrift");
  // A footer cut short inside a struct.
  bad = good_;
  const uint32_t shorter = footer_length() / 2;
  const std::string cut =
      good_.substr(0, good_.size() - 8 - footer_length()) + good_.substr(good_.size() - 8 - footer_length(), shorter);
  std::string file = cut;
  file.append(reinterpret_cast<const char*>(&shorter), 4);
  file += "PAR1";
  expect_error(file, "footer: thrift");
}

TEST_F(BadInput, MissingColumnAndRowGroup) {
  expect_error(good_, "no column 'nope'", "nope");
  const auto file = dir_ / "good.parquet";
  const Reader reader = Reader::open(file);
  const std::vector<size_t> groups{7};
  try {
    reader.read_column("index", groups);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("no row group 7"), std::string::npos) << e.what();
  }
}

TEST_F(BadInput, ChunkOutsideTheFile) {
  expect_error(with_footer([](FileMetaData& m) { m.row_groups[1].columns[3].meta_data->data_page_offset = 1 << 30; }),
               "column 'index' row group 1: chunk at offset", "index");
}

TEST_F(BadInput, PageRunsPastTheChunk) {
  expect_error(with_footer([](FileMetaData& m) { m.row_groups[0].columns[3].meta_data->total_compressed_size -= 1; }),
               "column 'index' row group 0: page at chunk offset 0", "index");
}

TEST_F(BadInput, UnknownCodec) {
  expect_error(
      with_footer([](FileMetaData& m) { m.row_groups[0].columns[2].meta_data->codec = static_cast<Codec>(42); }),
      "column 'timestamp' row group 0: page at chunk offset 0: codec <42> is not supported", "timestamp");
}

TEST_F(BadInput, UnknownEncoding) {
  // Rewrite the first page header of "index" with encoding 60 (one zigzag byte, like PLAIN).
  const FileMetaData metadata = footer();
  const auto offset = static_cast<size_t>(metadata.row_groups[0].columns[3].meta_data->data_page_offset);
  size_t header_size = 0;
  PageHeader header = decode_page_header(span_of(good_).subspan(offset), header_size);
  header.data_page->encoding = static_cast<Encoding>(60);
  const std::string encoded = encode_page_header(header);
  ASSERT_EQ(encoded.size(), header_size);
  std::string bad = good_;
  bad.replace(offset, header_size, encoded);
  expect_error(bad, "column 'index' row group 0: page at chunk offset 0: value encoding <60> is not supported",
               "index");
}

TEST_F(BadInput, LevelAndValueCountsDisagree) {
  expect_error(with_footer([](FileMetaData& m) { m.row_groups[0].columns[3].meta_data->num_values += 5; }),
               "column chunk ends after 10 of 15 values", "index");
  expect_error(with_footer([](FileMetaData& m) {
                 m.row_groups[0].num_rows -= 1;
                 m.row_groups[1].num_rows += 1;
               }),
               "holds 10 values for 9 rows", "index");
}

TEST_F(BadInput, SchemaDisagreesWithRowGroups) {
  expect_error(with_footer([](FileMetaData& m) { m.row_groups[0].columns.pop_back(); }),
               "row group 0 has 10 column chunks");
  expect_error(with_footer([](FileMetaData& m) { m.schema[0].num_children += 1; }),
               "footer: schema ends inside a group");
}

TEST_F(BadInput, EveryTruncationFailsCleanly) {
  // Cutting the file anywhere (and restoring the tail magic) must give an Error, never a crash.
  for (size_t cut = 12; cut < good_.size(); cut += 3) {
    std::string bad = good_.substr(0, cut);
    bad.replace(bad.size() - 4, 4, "PAR1");
    try {
      const Reader reader = Reader::from_buffer(bad, "cut.parquet");
      for (const ColumnDescriptor& c : reader.schema()) reader.read_column(c.path);
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("cut.parquet"), std::string::npos) << e.what();
    }
  }
}

}  // namespace
}  // namespace fibertune::parquet
