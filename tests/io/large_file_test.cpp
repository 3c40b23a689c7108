// A safetensors file over 4 GiB, made sparse so that it costs no disk space: 64-bit offsets
// must survive the header parser, the mapping and bytes().
#include <gtest/gtest.h>

#include <cstring>

#include "io/safetensors.h"
#include "support/test_support.h"

namespace fibertune::safetensors {
namespace {

using fibertune::testing::raw_file;
using fibertune::testing::supports_sparse_files;
using fibertune::testing::TempDirTest;
using fibertune::testing::write_with_hole;

class LargeFileTest : public TempDirTest {};

TEST_F(LargeFileTest, ReadsTensorsBeyondFourGiB) {
  if (!supports_sparse_files(dir_)) {
    GTEST_SKIP() << "the filesystem of " << dir_ << " has no sparse files; a 5 GiB test file "
                 << "would really be written";
  }
  const uint64_t big = uint64_t{5} << 30;
  const std::string size = std::to_string(big);
  const std::string header = R"({"big": {"dtype": "F32", "shape": [)" + std::to_string(big / 4) +
                             R"(], "data_offsets": [0, )" + size +
                             R"(]}, "tail": {"dtype": "F64", "shape": [3], "data_offsets": [)" + size + ", " +
                             std::to_string(big + 24) + "]}}";
  const double tail[3] = {1.5, -2.25, 1e300};
  const std::string tail_bytes(reinterpret_cast<const char*>(tail), sizeof tail);
  const auto path = dir_ / "large.safetensors";
  ASSERT_TRUE(write_with_hole(path, raw_file(header), big, tail_bytes));
  EXPECT_GT(std::filesystem::file_size(path), uint64_t{4} << 30);

  const File file = File::open(path);
  const TensorInfo& big_info = file.at("big");
  EXPECT_EQ(big_info.numel(), static_cast<int64_t>(big / 4));
  EXPECT_EQ(big_info.byte_size(), big);
  const TensorInfo& tail_info = file.at("tail");
  EXPECT_EQ(tail_info.begin, big);
  const auto tail_view = file.bytes(tail_info);
  ASSERT_EQ(tail_view.size(), sizeof tail);
  EXPECT_EQ(std::memcmp(tail_view.data(), tail, sizeof tail), 0);
  const auto big_view = file.bytes(big_info);
  EXPECT_EQ(big_view.size(), big);
  EXPECT_EQ(big_view[big - 1], std::byte{0});  // the last byte of the hole, past 4 GiB
  EXPECT_EQ(big_view.data() + big, tail_view.data());
}

}  // namespace
}  // namespace fibertune::safetensors
