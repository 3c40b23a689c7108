#include "io/safetensors.h"

#include <gtest/gtest.h>
#include <sys/mman.h>
#include <unistd.h>

#include <cstring>
#include <numeric>

#include "core/error.h"
#include "support/test_support.h"

namespace fibertune::safetensors {
namespace {

using fibertune::testing::raw_file;
using fibertune::testing::read_bytes;
using fibertune::testing::TempDirTest;
using fibertune::testing::write_with_hole;

constexpr DType kAllDTypes[] = {DType::kF64, DType::kF32, DType::kF16, DType::kBF16, DType::kI64,
                                DType::kI32, DType::kI16, DType::kI8,  DType::kU8,   DType::kBool};

// numel * dtype_size distinct-ish bytes, so a misplaced tensor cannot compare equal.
std::vector<std::byte> pattern(size_t size, unsigned seed) {
  std::vector<std::byte> bytes(size);
  for (size_t i = 0; i < size; ++i) bytes[i] = static_cast<std::byte>((i * 7 + seed * 31) & 0xff);
  return bytes;
}

std::vector<std::byte> as_vector(std::span<const std::byte> bytes) { return {bytes.begin(), bytes.end()}; }

TEST(DTypeTest, NamesSizesAndParsingAgree) {
  const size_t sizes[] = {8, 4, 2, 2, 8, 4, 2, 1, 1, 1};
  for (size_t i = 0; i < std::size(kAllDTypes); ++i) {
    const DType dtype = kAllDTypes[i];
    EXPECT_EQ(dtype_size(dtype), sizes[i]) << dtype_name(dtype);
    EXPECT_EQ(parse_dtype(dtype_name(dtype), "ctx"), dtype);
  }
  EXPECT_EQ(dtype_name(DType::kBF16), "BF16");
  EXPECT_EQ(dtype_name(DType::kBool), "BOOL");
}

TEST(DTypeTest, UnknownDTypeNamesContext) {
  try {
    parse_dtype("F128", "where.safetensors: tensor 'w'");
    FAIL() << "expected an error";
  } catch (const Error& e) {
    const std::string message = e.what();
    EXPECT_NE(message.find("where.safetensors: tensor 'w'"), std::string::npos) << message;
    EXPECT_NE(message.find("F128"), std::string::npos) << message;
  }
}

TEST(TensorInfoTest, NumelAndByteSize) {
  TensorInfo info{"w", DType::kF32, {2, 3, 4}, 8, 104};
  EXPECT_EQ(info.numel(), 24);
  EXPECT_EQ(info.byte_size(), 96u);
  info.shape = {};
  EXPECT_EQ(info.numel(), 1);
  info.shape = {5, 0};
  EXPECT_EQ(info.numel(), 0);
  info.shape = {int64_t{1} << 40, int64_t{1} << 40};
  EXPECT_THROW(info.numel(), Error);
}

class SafetensorsFileTest : public TempDirTest {};

TEST_F(SafetensorsFileTest, RoundTripsEveryDTypeIncludingScalarAndEmptyTensors) {
  std::vector<std::vector<std::byte>> storage;
  std::vector<TensorView> views;
  for (DType dtype : kAllDTypes) {
    const std::string name(dtype_name(dtype));
    const size_t size = dtype_size(dtype);
    storage.push_back(pattern(6 * size, static_cast<unsigned>(views.size())));
    views.push_back({name + ".matrix", dtype, {2, 3}, storage.back()});
    storage.push_back(pattern(size, static_cast<unsigned>(views.size())));
    views.push_back({name + ".scalar", dtype, {}, storage.back()});
    views.push_back({name + ".empty", dtype, {0, 4}, {}});
  }
  write(dir_ / "all.safetensors", views);

  const File file = File::open(dir_ / "all.safetensors");
  ASSERT_EQ(file.tensors().size(), views.size());
  for (const auto& view : views) {
    const TensorInfo& info = file.at(view.name);
    EXPECT_EQ(info.dtype, view.dtype) << view.name;
    EXPECT_EQ(info.shape, view.shape) << view.name;
    EXPECT_EQ(info.numel(), view.shape.empty() ? 1 : view.shape[0] * view.shape[1]) << view.name;
    EXPECT_EQ(as_vector(file.bytes(info)), as_vector(view.bytes)) << view.name;
  }
  EXPECT_TRUE(file.metadata().empty());
}

TEST_F(SafetensorsFileTest, RoundTripsMetadata) {
  const std::map<std::string, std::string> metadata = {
      {"eta", "0.0001"}, {"empty", ""}, {"quoted \"key\"", "line\nbreak"}, {"unicode", "\u00e9t\u00e9"}};
  write(dir_ / "meta.safetensors", {}, metadata);
  const File file = File::open(dir_ / "meta.safetensors");
  EXPECT_EQ(file.metadata(), metadata);
  EXPECT_TRUE(file.tensors().empty());
}

TEST_F(SafetensorsFileTest, DataSectionStartsAtAMultipleOfEightAfterSpacePadding) {
  const auto data = pattern(3, 0);
  for (size_t length = 1; length <= 16; ++length) {
    const auto path = dir_ / ("pad" + std::to_string(length) + ".safetensors");
    write(path, {{std::string(length, 'n'), DType::kU8, {3}, data}}, {{"k", std::string(length, 'v')}});
    const File file = File::open(path);
    EXPECT_EQ(file.data_offset() % 8, 0u) << length;
    const std::string raw = read_bytes(path);
    ASSERT_EQ(raw.size(), file.data_offset() + 3) << length;
    const std::string header = raw.substr(8, file.data_offset() - 8);
    const size_t json_end = header.rfind('}');
    EXPECT_EQ(header.find_first_not_of(' ', json_end + 1), std::string::npos) << header;
  }
}

TEST_F(SafetensorsFileTest, LaysTensorsOutInTheOrderGiven) {
  const auto a = pattern(8, 1), b = pattern(4, 2), c = pattern(2, 3);
  write(dir_ / "order.safetensors",
        {{"z", DType::kF64, {1}, a}, {"a", DType::kF32, {1}, b}, {"m", DType::kF16, {1}, c}});
  const File file = File::open(dir_ / "order.safetensors");
  EXPECT_EQ(file.at("z").begin, 0u);
  EXPECT_EQ(file.at("a").begin, 8u);
  EXPECT_EQ(file.at("m").begin, 12u);
  ASSERT_EQ(file.tensors().size(), 3u);
  EXPECT_EQ(file.tensors()[0].name, "z");  // tensors() lists them in data-section order
  EXPECT_EQ(file.tensors()[2].name, "m");
}

TEST_F(SafetensorsFileTest, BytesAreViewsIntoTheMappingThatKeepaliveExtends) {
  const auto a = pattern(40, 1), b = pattern(24, 2);
  write(dir_ / "views.safetensors", {{"a", DType::kF64, {5}, a}, {"b", DType::kI32, {2, 3}, b}});
  std::span<const std::byte> view;
  std::shared_ptr<const void> keepalive;
  {
    const File file = File::open(dir_ / "views.safetensors");
    const auto first = file.bytes(file.at("a"));
    const auto second = file.bytes(file.at("b"));
    EXPECT_EQ(second.data() - first.data(), 40);  // adjacent in one mapping: nothing was copied
    EXPECT_EQ(file.bytes(file.at("b")).data(), second.data());
    view = second;
    keepalive = file.keepalive();
  }
  EXPECT_EQ(as_vector(view), b);  // the File is gone; the mapping is not
}

// Whether the page holding `address` of a file mapping is in the page cache.
bool page_is_cached(const std::byte* address) {
  const auto page = static_cast<uintptr_t>(::sysconf(_SC_PAGESIZE));
  void* start = reinterpret_cast<void*>(reinterpret_cast<uintptr_t>(address) / page * page);
  unsigned char resident = 0;
  EXPECT_EQ(::mincore(start, page, &resident), 0);
  return (resident & 1) != 0;
}

TEST_F(SafetensorsFileTest, OpenReadsOnlyTheHeader) {
  // A 64 MiB tensor that is a hole in the file, then a small tensor after it.
  const uint64_t hole = uint64_t{64} << 20;
  const std::string size = std::to_string(hole);
  const std::string header = R"({"hole": {"dtype": "U8", "shape": [)" + size + R"(], "data_offsets": [0, )" + size +
                             R"(]}, "tail": {"dtype": "I32", "shape": [2], "data_offsets": [)" + size + ", " +
                             std::to_string(hole + 8) + "]}}";
  const int32_t tail[2] = {-7, 123456};
  const std::string tail_bytes(reinterpret_cast<const char*>(tail), sizeof tail);
  const bool sparse = write_with_hole(dir_ / "lazy.safetensors", raw_file(header), hole, tail_bytes);

  const File file = File::open(dir_ / "lazy.safetensors");
  const auto hole_bytes = file.bytes(file.at("hole"));
  EXPECT_EQ(hole_bytes.size(), hole);
  // Nobody has read the middle of the hole, so it can only be cached if open() read it.
  if (sparse) {
    EXPECT_FALSE(page_is_cached(hole_bytes.data() + hole / 2));
  }
  const auto tail_view = file.bytes(file.at("tail"));
  EXPECT_EQ(tail_view.data(), hole_bytes.data() + hole);
  EXPECT_EQ(std::memcmp(tail_view.data(), tail, sizeof tail), 0);
  EXPECT_EQ(hole_bytes[hole / 2], std::byte{0});
}

TEST_F(SafetensorsFileTest, FindAndAt) {
  const auto a = pattern(4, 1);
  write(dir_ / "f.safetensors", {{"a", DType::kF32, {1}, a}});
  const File file = File::open(dir_ / "f.safetensors");
  EXPECT_NE(file.find("a"), nullptr);
  EXPECT_EQ(file.find("b"), nullptr);
  try {
    file.at("b");
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()), (dir_ / "f.safetensors").string() + ": no tensor named 'b'");
  }
}

// Writer validation: each error names the file and tensor, and nothing is written.
class WriterValidationTest : public TempDirTest {
 protected:
  void expect_rejected(const std::vector<TensorView>& views, const std::string& expected,
                       const std::map<std::string, std::string>& metadata = {}) {
    const auto path = dir_ / "out.safetensors";
    try {
      write(path, views, metadata);
      FAIL() << "expected an error containing " << expected;
    } catch (const Error& e) {
      const std::string message = e.what();
      EXPECT_EQ(message.rfind(path.string() + ": ", 0), 0u) << message;
      EXPECT_NE(message.find(expected), std::string::npos) << message;
      EXPECT_EQ(message.find('\n'), std::string::npos) << message;
    }
    EXPECT_FALSE(std::filesystem::exists(path));
    EXPECT_TRUE(std::filesystem::is_empty(dir_));
  }
  std::vector<std::byte> eight_ = pattern(8, 0);
};

TEST_F(WriterValidationTest, ByteSizeMustMatchShape) {
  expect_rejected({{"w", DType::kF32, {3}, eight_}}, "tensor 'w': shape [3] of F32 needs 12 bytes");
}

TEST_F(WriterValidationTest, NamesMustBeUnique) {
  expect_rejected({{"w", DType::kU8, {8}, eight_}, {"w", DType::kU8, {8}, eight_}}, "duplicate tensor name 'w'");
}

TEST_F(WriterValidationTest, MetadataNameIsReserved) {
  expect_rejected({{"__metadata__", DType::kU8, {8}, eight_}}, "reserved");
}

TEST_F(WriterValidationTest, DimensionsMustBeNonNegative) {
  expect_rejected({{"w", DType::kU8, {-8}, eight_}}, "tensor 'w': negative dimension -8");
}

TEST_F(WriterValidationTest, ShapeMustNotOverflow) {
  expect_rejected({{"w", DType::kF64, {int64_t{1} << 62}, eight_}}, "overflows");
}

TEST_F(WriterValidationTest, NamesAndMetadataMustBeUtf8) {
  expect_rejected({{"bad\xff", DType::kU8, {8}, eight_}}, "not valid UTF-8");
  expect_rejected({}, "metadata key 'k'", {{"k", "\xc3"}});
}

TEST(ReferenceFileTest, ReadsObjectiveSmall) {
  const File file = File::open(FIBERTUNE_TEST_DATA_DIR "/objective/small.safetensors");
  EXPECT_EQ(file.metadata().at("eta"), "0.0001");
  const TensorInfo& tokens = file.at("in.tokens");
  EXPECT_EQ(tokens.dtype, DType::kF64);
  EXPECT_EQ(tokens.shape, (std::vector<int64_t>{2, 5, 12}));
  EXPECT_EQ(tokens.byte_size(), 2u * 5 * 12 * 8);
  double first = 0;
  std::memcpy(&first, file.bytes(tokens).data(), sizeof first);
  EXPECT_DOUBLE_EQ(first, -0.31128955419003207);
  for (const auto& info : file.tensors()) EXPECT_EQ(info.dtype, DType::kF64) << info.name;
}

}  // namespace
}  // namespace fibertune::safetensors
