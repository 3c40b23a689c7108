// The HDF5 reader against files written by libhdf5's C API (hdf5_writer.h) and by h5py
// (tests/fixtures/sources/make_fixtures.py), and against missing, foreign, truncated and
// corrupted files.
#include <gtest/gtest.h>

#include <cstring>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "core/error.h"
#include "io/hdf5/hdf5.h"
#include "support/test_support.h"
#if FIBERTUNE_TEST_HAVE_HDF5
#include "hdf5_writer.h"
#endif

namespace fibertune::hdf5 {
namespace {

namespace fs = std::filesystem;
using fibertune::testing::expect_error;
using fibertune::testing::TempDirTest;

const fs::path kLiberoFixture =
    fs::path(FIBERTUNE_TEST_DATA_DIR) / "sources" / "libero" / "pick_up_the_red_block_demo.hdf5";

class Hdf5Test : public TempDirTest {
 protected:
  void SetUp() override {
    TempDirTest::SetUp();
    if (!available()) GTEST_SKIP() << "fibertune was built without libhdf5 (Debian: libhdf5-dev)";
  }
};

TEST(Hdf5Build, OpeningSaysWhetherSupportWasBuilt) {
  if (available()) {
    EXPECT_NO_THROW(File{kLiberoFixture});
  } else {
    expect_error([] { File{kLiberoFixture}; }, {"HDF5 support was not built", "libhdf5-dev"});
  }
}

#if FIBERTUNE_TEST_HAVE_HDF5

// A file with groups named so that byte order differs from numeric order, a big-endian float
// dataset, a gzip-chunked image dataset and attributes of every supported kind.
fs::path write_sample(const fs::path& path) {
  fibertune::testing::H5TestWriter w(path);
  for (const char* g : {"data/demo_10", "data/demo_2", "data/demo_0/obs"}) w.group(g);
  std::vector<double> actions(3 * 7);
  for (size_t i = 0; i < actions.size(); ++i) actions[i] = 0.1 * static_cast<double>(i) - 1.0;
  w.dataset("data/demo_0/actions", {3, 7}, actions, H5T_IEEE_F64BE);
  std::vector<uint8_t> image(2 * 4 * 6 * 3);
  for (size_t i = 0; i < image.size(); ++i) image[i] = static_cast<uint8_t>(i * 7);
  w.dataset("data/demo_0/obs/agentview_rgb", {2, 4, 6, 3}, image, -1, 4);
  w.dataset("data/demo_0/dones", {3}, std::vector<int32_t>{0, 0, 1});
  w.string_attribute("data", "problem_info", R"({"language_instruction": "open the drawer"})");
  w.string_attribute("data", "env_name", "Libero_Kitchen", false);
  w.attribute<int64_t>("data", "num_demos", {3});
  w.attribute<double>("data/demo_0", "init_state", {0.5, -0.25, 2.0}, {3});
  w.attribute<float>("data/demo_0", "scale", {1.5f});
  return path;
}

TEST_F(Hdf5Test, ListsGroupsAndDatasetsInNameOrder) {
  const File f(write_sample(dir_ / "sample.hdf5"));
  EXPECT_EQ(f.children("/"), (std::vector<std::string>{"data"}));
  EXPECT_EQ(f.children("data"), (std::vector<std::string>{"demo_0", "demo_10", "demo_2"}));
  EXPECT_EQ(f.groups("data/demo_0"), (std::vector<std::string>{"obs"}));
  EXPECT_EQ(f.datasets("/data/demo_0/"), (std::vector<std::string>{"actions", "dones"}));
  EXPECT_EQ(f.kind("data"), ObjectKind::kGroup);
  EXPECT_EQ(f.kind("data/demo_0/actions"), ObjectKind::kDataset);
  EXPECT_EQ(f.kind("data/demo_0/missing"), ObjectKind::kMissing);
  EXPECT_EQ(f.kind("nope/deeper/still"), ObjectKind::kMissing);
  EXPECT_FALSE(f.has("data/demo_3"));
  EXPECT_TRUE(f.has("data/demo_0/obs/agentview_rgb"));
}

TEST_F(Hdf5Test, ReadsDatasetsWithConversion) {
  const File f(write_sample(dir_ / "sample.hdf5"));
  const DatasetInfo info = f.dataset_info("data/demo_0/actions");
  EXPECT_EQ(info.type, ElementType::kFloat64);
  EXPECT_EQ(info.shape, (std::vector<int64_t>{3, 7}));
  EXPECT_EQ(info.numel(), 21);
  // Stored big-endian: libhdf5 swaps, and narrows to float32 on request.
  const auto as_double = f.read<double>("data/demo_0/actions");
  const auto as_float = f.read<float>("data/demo_0/actions");
  ASSERT_EQ(as_double.size(), 21u);
  for (size_t i = 0; i < 21; ++i) {
    EXPECT_EQ(as_double[i], 0.1 * static_cast<double>(i) - 1.0);
    EXPECT_EQ(as_float[i], static_cast<float>(0.1 * static_cast<double>(i) - 1.0));
  }
  const auto image = f.read<uint8_t>("data/demo_0/obs/agentview_rgb");
  EXPECT_EQ(f.dataset_info("data/demo_0/obs/agentview_rgb").shape, (std::vector<int64_t>{2, 4, 6, 3}));
  ASSERT_EQ(image.size(), 144u);
  for (size_t i = 0; i < image.size(); ++i) EXPECT_EQ(image[i], static_cast<uint8_t>(i * 7)) << i;
  EXPECT_EQ(f.read<int64_t>("data/demo_0/dones"), (std::vector<int64_t>{0, 0, 1}));
  EXPECT_EQ(f.read<double>("data/demo_0/dones"), (std::vector<double>{0, 0, 1}));
}

TEST_F(Hdf5Test, ReadsAttributes) {
  const File f(write_sample(dir_ / "sample.hdf5"));
  EXPECT_EQ(f.attribute_names("data"), (std::vector<std::string>{"env_name", "num_demos", "problem_info"}));
  EXPECT_TRUE(f.has_attribute("data", "num_demos"));
  EXPECT_FALSE(f.has_attribute("data", "total"));
  EXPECT_EQ(f.attribute("data", "problem_info").as_string(), R"({"language_instruction": "open the drawer"})");
  EXPECT_EQ(f.attribute("data", "env_name").as_string(), "Libero_Kitchen");  // fixed-length
  EXPECT_EQ(f.attribute("data", "num_demos").as_int(), 3);
  EXPECT_EQ(f.attribute("data", "num_demos").as_number(), 3.0);
  const Attribute init = f.attribute("data/demo_0", "init_state");
  EXPECT_EQ(init.type, ElementType::kFloat64);
  EXPECT_EQ(init.shape, (std::vector<int64_t>{3}));
  EXPECT_EQ(init.numbers, (std::vector<double>{0.5, -0.25, 2.0}));
  EXPECT_EQ(f.attribute("data/demo_0", "scale").as_number(), 1.5);
}

TEST_F(Hdf5Test, ErrorsNameTheFileAndObject) {
  const fs::path path = write_sample(dir_ / "sample.hdf5");
  const File f(path);
  const std::string p = path.string();
  expect_error([&] { f.read<int32_t>("data/demo_0/actions"); },
               {p, "data/demo_0/actions", "float64, cannot be read as int32"});
  expect_error([&] { f.read<float>("data/demo_0/missing"); }, {p, "data/demo_0/missing", "no such dataset"});
  expect_error([&] { f.read<float>("data/demo_0"); }, {p, "data/demo_0", "is a group, not a dataset"});
  expect_error([&] { f.children("data/demo_0/actions"); }, {p, "is a dataset, not a group"});
  expect_error([&] { f.attribute("data", "language_instruction"); },
               {p, "data", "no attribute 'language_instruction'", "env_name, num_demos, problem_info"});
  expect_error([&] { f.attribute("data", "num_demos").as_string(); },
               {p, "attribute 'num_demos'", "int64", "not a string"});
  expect_error([&] { f.attribute("data/demo_0", "init_state").as_number(); },
               {"attribute 'init_state'", "shape [3]", "not a number"});
  expect_error([&] { f.attribute("data", "problem_info").as_int(); }, {"problem_info", "not an integer"});
  std::vector<std::byte> small(4);
  expect_error([&] { f.read_into("data/demo_0/dones", ElementType::kInt64, small); },
               {"data/demo_0/dones", "buffer of 4 bytes", "(24 bytes)"});
}

TEST_F(Hdf5Test, ReadsTheFileH5pyWrote) {
  const File f(kLiberoFixture);
  EXPECT_EQ(f.groups("data"), (std::vector<std::string>{"demo_0", "demo_1"}));
  EXPECT_EQ(f.attribute("data", "num_demos").as_int(), 2);
  EXPECT_NE(f.attribute("data", "problem_info").as_string().find("\"language_instruction\": \"pick up"),
            std::string::npos);
  EXPECT_EQ(f.attribute("data/demo_1", "num_samples").as_int(), 3);
  EXPECT_EQ(f.attribute("data/demo_0", "model_file").as_string(), "<mujoco model='tabletop'/>");
  const DatasetInfo agent = f.dataset_info("data/demo_0/obs/agentview_rgb");
  EXPECT_EQ(agent.type, ElementType::kUInt8);
  EXPECT_EQ(agent.shape, (std::vector<int64_t>{4, 16, 12, 3}));
  const auto pixels = f.read<uint8_t>("data/demo_0/obs/agentview_rgb");  // gzip-compressed
  EXPECT_EQ(pixels[0], 255);
  EXPECT_EQ(pixels[1], 0);
  // make_fixtures.py: (40 t + 5 y + 3 x + 60 c + d) % 256 off the marker; t=1, y=2, x=3, c=1.
  EXPECT_EQ(pixels[((1 * 16 + 2) * 12 + 3) * 3 + 1], (40 + 10 + 9 + 60) % 256);
  const auto ee = f.read<double>("data/demo_1/obs/ee_states");
  ASSERT_EQ(ee.size(), 18u);
  EXPECT_DOUBLE_EQ(ee[1 * 6 + 4], 1 + 0.1 + 0.04);
}

TEST_F(Hdf5Test, MissingForeignAndTruncatedFilesAreErrors) {
  expect_error([&] { File{dir_ / "absent.hdf5"}; }, {"absent.hdf5", "no such file"});
  const fs::path text = dir_ / "text.hdf5";
  fibertune::testing::write_bytes(text, "this is not an HDF5 file at all, just text\n");
  expect_error([&] { File{text}; }, {text.string(), "not an HDF5 file"});
  const std::string bytes = fibertune::testing::read_bytes(kLiberoFixture);
  for (size_t keep : {size_t{600}, bytes.size() / 2, bytes.size() - 100}) {
    const fs::path cut = dir_ / ("cut_" + std::to_string(keep) + ".hdf5");
    fibertune::testing::write_bytes(cut, std::string_view(bytes).substr(0, keep));
    expect_error([&] { File{cut}; }, {cut.string(), "cannot open the HDF5 file", "libhdf5:"});
  }
}

// Walks everything a source would touch: groups, attributes, every dataset's data.
void walk(const File& f, const std::string& group) {
  for (const auto& name : f.attribute_names(group)) (void)f.attribute(group, name);
  for (const auto& name : f.children(group)) {
    const std::string path = group == "/" ? name : group + "/" + name;
    if (f.kind(path) == ObjectKind::kGroup) {
      walk(f, path);
    } else if (f.kind(path) == ObjectKind::kDataset) {
      for (const auto& a : f.attribute_names(path)) (void)f.attribute(path, a);
      (void)f.read<double>(path);
    }
  }
}

// Overwritten bytes anywhere in the file must give a fibertune::Error or, where they hit raw
// data, different values: never a crash or libhdf5 output. (libhdf5 is not hardened against
// every malicious file; this covers damaged ones.)
TEST_F(Hdf5Test, DamagedBytesGiveErrorsNotCrashes) {
  const std::string bytes = fibertune::testing::read_bytes(kLiberoFixture);
  int errors = 0;
  for (size_t offset = 0; offset + 16 < bytes.size(); offset += bytes.size() / 23) {
    std::string damaged = bytes;
    std::memset(damaged.data() + offset, 0xA5, 16);
    const fs::path path = dir_ / "damaged.hdf5";
    fibertune::testing::write_bytes(path, damaged);
    try {
      const File f(path);
      walk(f, "/");
    } catch (const Error& e) {
      ++errors;
      EXPECT_NE(std::string(e.what()).find(path.string()), std::string::npos) << e.what();
    }
  }
  EXPECT_GT(errors, 0);
}

#endif  // FIBERTUNE_TEST_HAVE_HDF5

}  // namespace
}  // namespace fibertune::hdf5
