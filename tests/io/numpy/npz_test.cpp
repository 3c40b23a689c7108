#include <gtest/gtest.h>

#include "core/limits.h"
#include "io/numpy/deflate.h"
#include "io/numpy/npy.h"
#include "io/numpy/npz.h"
#include "io/numpy/zip.h"
#include "numpy_test_support.h"
#include "support/npz_writer.h"
#include "support/test_support.h"

namespace fibertune::numpy {
namespace {

using fibertune::testing::write_npz;
using fibertune::testing::ZipMethod;
using testing::expect_error;
using testing::fixture;
using testing::to_bytes;

class NpzTest : public fibertune::testing::TempDirTest {};

// a = arange(12, f4).reshape(3, 4), b = arange(5, i8), as make_fixtures.py saves them.
void expect_savez_arrays(const NpzFile& npz) {
  EXPECT_EQ(npz.names(), (std::vector<std::string>{"a", "b"}));
  const Array a = npz.read("a");
  EXPECT_EQ(a.shape(), (std::vector<int64_t>{3, 4}));
  for (int i = 0; i < 12; ++i) EXPECT_EQ(a.values<float>()[i], static_cast<float>(i));
  const Array b = npz.read("b.npy");
  for (int i = 0; i < 5; ++i) EXPECT_EQ(b.values<int64_t>()[i], i);
}

TEST_F(NpzTest, ReadsSavez) { expect_savez_arrays(NpzFile(fixture("savez.npz"))); }

TEST_F(NpzTest, ReadsSavezCompressed) { expect_savez_arrays(NpzFile(fixture("savez_compressed.npz"))); }

TEST_F(NpzTest, ReadsCalvinEpisode) {
  const NpzFile episode(fixture("episode_0000000.npz"));
  EXPECT_TRUE(episode.contains("rel_actions"));
  EXPECT_FALSE(episode.contains("depth_static"));
  const Array rgb = episode.read("rgb_static");
  ASSERT_EQ(rgb.shape(), (std::vector<int64_t>{200, 200, 3}));
  const auto pixels = rgb.values<uint8_t>();
  for (int y = 0; y < 200; ++y) {
    for (int x = 0; x < 200; ++x) {
      for (int c = 0; c < 3; ++c) {
        ASSERT_EQ(pixels[(y * 200 + x) * 3 + c], ((x / 8) * 16 + (y / 8) * 4 + c * 50) % 256);
      }
    }
  }
  const Array gripper = episode.read("rgb_gripper");
  ASSERT_EQ(gripper.shape(), (std::vector<int64_t>{84, 84, 3}));
  EXPECT_EQ(gripper.values<uint8_t>()[(83 * 84 + 83) * 3 + 2], ((83 / 4) * 8 + (83 / 4) * 2 + 60) % 256);
  const Array robot_obs_array = episode.read("robot_obs");
  const auto robot_obs = robot_obs_array.values<double>();
  ASSERT_EQ(robot_obs.size(), 15u);
  for (int i = 0; i < 15; ++i) EXPECT_EQ(robot_obs[i], i * 0.25 - 1.0);
  const Array rel_actions_array = episode.read("rel_actions");
  const auto rel_actions = rel_actions_array.values<double>();
  ASSERT_EQ(rel_actions.size(), 7u);
  for (int i = 0; i < 7; ++i) EXPECT_EQ(rel_actions[i], (i - 3) / 8.0);
  EXPECT_EQ(episode.read("actions").values<double>()[6], 1.5);
  expect_error([&] { episode.read("depth_static"); },
               {"episode_0000000.npz: no array 'depth_static' (has: rgb_static, rgb_gripper"});
}

TEST_F(NpzTest, ReadsStoredAndDeflatedArchivesOfLibzip) {
  const Array a = Array::from_values<double>({2, 2}, std::vector<double>{1, 2, 3, 4});
  const Array empty(DType::kInt8, {0});
  const Array scalar = Array::from_values<uint16_t>({}, std::vector<uint16_t>{7});
  for (auto method : {ZipMethod::kStored, ZipMethod::kDeflated}) {
    const auto path = dir_ / "out.npz";
    write_npz(path, {{"a", a}, {"empty", empty}, {"scalar", scalar}}, method);
    const NpzFile npz(path);
    EXPECT_EQ(npz.names(), (std::vector<std::string>{"a", "empty", "scalar"}));
    EXPECT_EQ(npz.read("a"), a);
    EXPECT_EQ(npz.read("empty"), empty);
    EXPECT_EQ(npz.read("scalar"), scalar);
  }
}

TEST_F(NpzTest, EncodesTheSameMembersAsNumPy) {
  // encode_npy gives np.savez's member bytes exactly (only the zip container differs).
  const NpzFile numpy_file(fixture("savez.npz"));
  const auto path = dir_ / "same.npz";
  const Array a = numpy_file.read("a");
  const Array b = numpy_file.read("b");
  write_npz(path, {{"a", a}, {"b", b}});
  const auto ours = fibertune::testing::read_bytes(path);
  const auto theirs = fibertune::testing::read_bytes(fixture("savez.npz"));
  const ZipReader our_zip(std::as_bytes(std::span(ours)), "ours");
  const ZipReader their_zip(std::as_bytes(std::span(theirs)), "theirs");
  for (const char* name : {"a.npy", "b.npy"}) {
    EXPECT_EQ(our_zip.read(*our_zip.find(name)), their_zip.read(*their_zip.find(name))) << name;
  }
}

TEST_F(NpzTest, ComputesCrc32) {
  EXPECT_EQ(crc32(to_bytes("123456789")), 0xCBF43926u);  // the standard check value
  EXPECT_EQ(crc32(to_bytes("")), 0u);
}

// An archive with one member "x.npy" holding `content`, stored or deflated, from libzip.
std::string archive(std::string_view content, bool deflate = false) {
  return fibertune::testing::zip_bytes({{"x.npy", to_bytes(content)}},
                                       deflate ? ZipMethod::kDeflated : ZipMethod::kStored);
}

// Where the first member's data begins: after its local header, name and extra field.
size_t first_data_offset(const std::string& archive) {
  const auto u16 = [&](size_t at) {
    return static_cast<size_t>(static_cast<uint8_t>(archive[at])) |
           static_cast<size_t>(static_cast<uint8_t>(archive[at + 1])) << 8;
  };
  return 30 + u16(26) + u16(28);
}

std::vector<std::byte> read_member(const std::string& bytes) {
  const ZipReader zip(std::as_bytes(std::span(bytes)), "a.npz");
  EXPECT_EQ(zip.entries().size(), 1u);
  return zip.read(zip.entries().at(0));
}

TEST_F(NpzTest, RejectsBadArchives) {
  const std::string good = archive("hello");
  EXPECT_EQ(testing::to_string(read_member(good)), "hello");
  const size_t data_offset = first_data_offset(good);

  expect_error([] { read_member("PK"); }, {"a.npz: not a zip archive"});
  expect_error([&] { read_member(good.substr(0, good.size() - 1)); }, {"no end of central directory"});
  std::string corrupt = good;
  corrupt[data_offset] = 'j';
  expect_error([&] { read_member(corrupt); }, {"a.npz: member 'x.npy': CRC-32 mismatch"});
  std::string bad_local = good;
  bad_local[0] = 'X';
  expect_error([&] { read_member(bad_local); }, {"member 'x.npy': bad local header"});
  // Central directory entry: compressed size at +20, local header offset at +42.
  const size_t central = good.find("PK\x01\x02");
  std::string too_big = good;
  too_big[central + 20] = 0x7f;
  too_big[central + 24] = 0x7f;
  expect_error([&] { read_member(too_big); }, {"member 'x.npy'", "runs past the end"});
  std::string far_offset = good;
  far_offset[central + 42] = 0x70;
  expect_error([&] { read_member(far_offset); }, {"member 'x.npy'", "runs past the end"});
  std::string method = good;
  method[central + 10] = 12;
  expect_error([&] { read_member(method); }, {"unsupported compression method 12"});
  std::string count = good;
  const size_t end = good.find("PK\x05\x06");
  count[end + 8] = 9;
  count[end + 10] = 9;
  expect_error([&] { read_member(count); }, {"cannot hold 9 entries"});
  std::string directory = good;
  directory[end + 16] = 0x7f;
  expect_error([&] { read_member(directory); }, {"central directory", "out of bounds"});

  std::string deflated = archive(std::string(1000, 'z'), true);
  EXPECT_EQ(read_member(deflated).size(), 1000u);
  const size_t deflated_central = deflated.find("PK\x01\x02");
  std::string lying = deflated;
  lying[deflated_central + 24] = static_cast<char>(0xe9);  // declares 1001 bytes
  expect_error([&] { read_member(lying); }, {"member 'x.npy'", "declared 1001"});
  std::string garbage = deflated;
  garbage[first_data_offset(deflated)] = static_cast<char>(0xff);
  expect_error([&] { read_member(garbage); }, {"member 'x.npy'"});
}

TEST_F(NpzTest, ReportsBadMembersWithTheirName) {
  const auto path = dir_ / "bad.npz";
  fibertune::testing::write_bytes(path, archive("not an npy file"));
  expect_error([&] { NpzFile(path).read("x"); }, {"bad.npz: member 'x.npy': not a .npy file"});
}

TEST_F(NpzTest, RefusesMembersThatTogetherInflatePastTheArchivesBudget) {
  // Three members of 400 kB of zeros, each deflated about 1000:1 (within what DEFLATE can do,
  // which inflate_raw checks per member), in an archive of a few kB whose budget is the floor.
  ScopedLimits floor;
  floor->decode_floor_bytes = 1 << 20;
  const Array zeros(DType::kUInt8, {400'000});
  const auto path = dir_ / "many.npz";
  write_npz(path, {{"a", zeros}, {"b", zeros}, {"c", zeros}}, ZipMethod::kDeflated);
  const uint64_t file_size = std::filesystem::file_size(path);
  ASSERT_LT(file_size * limits().decode_max_ratio, uint64_t{1} << 20);
  const uint64_t member_size = encode_npy(zeros).size();

  const NpzFile npz(path);
  EXPECT_EQ(npz.read("a"), zeros);
  EXPECT_EQ(npz.read("b"), zeros);
  expect_error([&] { npz.read("c"); }, {path.string() + ": member 'c.npy' needs " + std::to_string(member_size) +
                                            " more bytes, over the decode budget of 1048576 bytes for a file of " +
                                            std::to_string(file_size) + " bytes",
                                        "(the decode_floor_bytes limit; raise it with --limit decode_floor_bytes=N)"});
  // Each member is charged once: reading one again is the caller's doing, not the file's.
  EXPECT_EQ(npz.read("a"), zeros);
  // Alone, within an archive's budget of its own, the member is fine.
  EXPECT_EQ(NpzFile(path).read("c"), zeros);
}

TEST_F(NpzTest, RefusesADeflateBombBeforeInflatingIt) {
  ScopedLimits floor;
  floor->decode_floor_bytes = 1 << 20;
  const std::string bomb = archive(std::string(2'000'000, '\0'), true);
  ASSERT_LT(bomb.size(), 4'000u);
  expect_error([&] { read_member(bomb); },
               {"a.npz: member 'x.npy' needs 2000000 more bytes, over the decode budget of 1048576 "
                "bytes for a file of " +
                    std::to_string(bomb.size()) + " bytes",
                "decode_floor_bytes"});
}

TEST_F(NpzTest, ReadsZip64Records) {
  // Writers use ZIP64 only past 4 GiB or 65535 members, so build the records by hand: one stored member whose
  // central entry keeps its sizes and offset in a ZIP64 extra, found through a ZIP64 end record.
  const std::string content = "zip64!";
  const uint32_t crc = crc32(to_bytes(content));
  std::string bytes;
  const auto put = [&bytes](uint64_t value, int width) {
    for (int i = 0; i < width; ++i) bytes += static_cast<char>((value >> (8 * i)) & 0xff);
  };
  // clang-format off (one record per line, its fields in APPNOTE order), its fields in APPNOTE order.
  put(0x04034b50, 4);
  put(45, 2);
  put(0, 2);
  put(0, 2);
  put(0, 4);
  put(crc, 4);
  put(0xffffffff, 4);
  put(0xffffffff, 4);
  put(5, 2);
  put(20, 2);
  bytes += "x.npy";
  put(1, 2);
  put(16, 2);
  put(content.size(), 8);
  put(content.size(), 8);
  bytes += content;
  const uint64_t directory = bytes.size();
  put(0x02014b50, 4);
  put(45, 2);
  put(45, 2);
  put(0, 2);
  put(0, 2);
  put(0, 4);
  put(crc, 4);
  put(0xffffffff, 4);
  put(0xffffffff, 4);
  put(5, 2);
  put(28, 2);
  put(0, 2);
  put(0, 2);
  put(0, 2);
  put(0, 4);
  put(0xffffffff, 4);
  bytes += "x.npy";
  put(1, 2);
  put(24, 2);
  put(content.size(), 8);
  put(content.size(), 8);
  put(0, 8);
  const uint64_t directory_size = bytes.size() - directory;
  const uint64_t record = bytes.size();
  put(0x06064b50, 4);
  put(44, 8);
  put(45, 2);
  put(45, 2);
  put(0, 4);
  put(0, 4);
  put(1, 8);
  put(1, 8);
  put(directory_size, 8);
  put(directory, 8);
  put(0x07064b50, 4);
  put(0, 4);
  put(record, 8);
  put(1, 4);
  put(0x06054b50, 4);
  put(0, 2);
  put(0, 2);
  put(0xffff, 2);
  put(0xffff, 2);
  put(0xffffffff, 4);
  put(0xffffffff, 4);
  put(0, 2);
  // clang-format on
  EXPECT_EQ(testing::to_string(read_member(bytes)), content);
}

}  // namespace
}  // namespace fibertune::numpy
