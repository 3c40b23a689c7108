// Our writer, read back by our reader: every value, null, empty list and row group survives.
#include <gtest/gtest.h>

#include <filesystem>

#include "io/parquet/reader.h"
#include "io/parquet/writer.h"
#include "parquet_test_support.h"
#include "support/test_support.h"

namespace fibertune::parquet {
namespace {

using fibertune::testing::TempDirTest;
using parquet::testing::lerobot_columns;
using parquet::testing::lerobot_schema;
using parquet::testing::write_lerobot;

void expect_same(const Column& expected, const Column& actual, const std::string& name) {
  SCOPED_TRACE(name);
  EXPECT_EQ(actual.num_rows, expected.num_rows);
  EXPECT_EQ(actual.values, expected.values);
  EXPECT_EQ(actual.offsets, expected.offsets);
  // The reader leaves a mask empty when nothing is null; the test data spells it out.
  auto normalise = [](const std::vector<uint8_t>& mask) {
    for (const uint8_t v : mask) {
      if (v == 0) return mask;
    }
    return std::vector<uint8_t>{};
  };
  EXPECT_EQ(actual.validity, normalise(expected.validity));
  EXPECT_EQ(actual.element_validity, normalise(expected.element_validity));
}

class RoundTrip : public TempDirTest, public ::testing::WithParamInterface<Codec> {};

TEST_P(RoundTrip, EveryColumnOfSeveralRowGroupsAndPages) {
  if (!codec_available(GetParam())) GTEST_SKIP() << to_string(GetParam()) << " is not in this build";
  const auto file = dir_ / "episode.parquet";
  WriterOptions options;
  options.compression = GetParam();
  options.rows_per_page = 7;  // several pages per chunk
  options.key_value_metadata = {{"info", std::string("fibertune test")}};
  write_lerobot(file, options, 3, 25);

  const Reader reader = Reader::open(file);
  ASSERT_EQ(reader.num_rows(), 75);
  ASSERT_EQ(reader.row_groups().size(), 3u);
  ASSERT_EQ(reader.key_value_metadata().size(), 1u);
  EXPECT_EQ(reader.key_value_metadata()[0].value, "fibertune test");
  EXPECT_EQ(reader.row_groups()[1].columns[0].codec, GetParam());

  std::vector<Column> expected = lerobot_columns(0, 75);
  const std::vector<ColumnDescriptor>& schema = reader.schema();
  ASSERT_EQ(schema.size(), expected.size());
  for (size_t c = 0; c < schema.size(); ++c)
    expect_same(expected[c], reader.read_column(schema[c].path), schema[c].path);
  EXPECT_EQ(schema[9].path, "observation.image.bytes");
  EXPECT_EQ(schema[10].path, "observation.image.path");
  EXPECT_EQ(schema[7].logical, LogicalKind::kString);

  // Statistics let a caller read only the row groups of episode 1 (rows 25..49).
  EXPECT_EQ(reader.row_groups_overlapping("episode_index", 1, 1), (std::vector<size_t>{1}));
  const std::vector<size_t> middle{1};
  expect_same(lerobot_columns(25, 25)[0], reader.read_column("observation.state", middle), "selected");
}

INSTANTIATE_TEST_SUITE_P(Codecs, RoundTrip,
                         ::testing::Values(Codec::kUncompressed, Codec::kSnappy, Codec::kZstd, Codec::kGzip),
                         [](const auto& info) { return to_string(info.param); });

class WriterTest : public TempDirTest {};

TEST_F(WriterTest, EmptyRowGroupAndEmptyFile) {
  const auto file = dir_ / "empty.parquet";
  Writer writer(file, lerobot_schema());
  writer.write_row_group(lerobot_columns(0, 0));
  writer.close();
  const Reader reader = Reader::open(file);
  EXPECT_EQ(reader.num_rows(), 0);
  const Column state = reader.read_column("observation.state");
  EXPECT_EQ(state.num_rows, 0);
  EXPECT_EQ(state.offsets, std::vector<int64_t>{0});
}

TEST_F(WriterTest, StatisticsHoldMinMaxAndNullCount) {
  const auto file = dir_ / "stats.parquet";
  write_lerobot(file, {}, 1, 30);
  const Reader reader = Reader::open(file);
  const auto& stats = reader.row_groups()[0].columns[5].statistics;  // "small": -i, null at i%5==1
  ASSERT_TRUE(stats.has_value());
  EXPECT_EQ(stats->null_count, 6);
  int32_t min = 0, max = 0;
  std::memcpy(&min, stats->min->data(), 4);
  std::memcpy(&max, stats->max->data(), 4);
  EXPECT_EQ(min, -29);
  EXPECT_EQ(max, 0);
}

TEST_F(WriterTest, NothingUnderTheFinalNameUntilClose) {
  const auto file = dir_ / "atomic.parquet";
  {
    Writer writer(file, lerobot_schema());
    writer.write_row_group(lerobot_columns(0, 10));
    EXPECT_FALSE(std::filesystem::exists(file));
  }  // destroyed without close: the temporary goes away too
  EXPECT_FALSE(std::filesystem::exists(file));
  EXPECT_TRUE(std::filesystem::is_empty(dir_));
}

TEST_F(WriterTest, BadColumnsFailWithOneLineAndLeaveNothing) {
  const auto file = dir_ / "bad.parquet";
  Writer writer(file, lerobot_schema());
  std::vector<Column> columns = lerobot_columns(0, 10);
  columns[3].values = std::vector<int32_t>(10);  // "index" is INT64
  try {
    writer.write_row_group(columns);
    FAIL() << "expected an error";
  } catch (const Error& e) {
    const std::string message = e.what();
    EXPECT_NE(message.find("bad.parquet"), std::string::npos) << message;
    EXPECT_NE(message.find("'index'"), std::string::npos) << message;
    EXPECT_EQ(message.find('\n'), std::string::npos) << message;
  }
  EXPECT_THROW(writer.close(), Error);
  EXPECT_TRUE(std::filesystem::is_empty(dir_));
}

TEST_F(WriterTest, RejectsNullsInRequiredColumnsAndBadOffsets) {
  Writer writer(dir_ / "x.parquet", lerobot_schema());
  std::vector<Column> columns = lerobot_columns(0, 4);
  columns[3].validity = {1, 0, 1, 1};  // "index" is required
  EXPECT_THROW(writer.write_row_group(columns), Error);

  Writer second(dir_ / "y.parquet", lerobot_schema());
  columns = lerobot_columns(0, 4);
  columns[0].offsets[2] = 100;
  EXPECT_THROW(second.write_row_group(columns), Error);
}

}  // namespace
}  // namespace fibertune::parquet
