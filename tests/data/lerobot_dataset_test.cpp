// The LeRobot reader: delta-index queries and padding, thread safety, and one clear error per
// kind of bad input (truncated or corrupt files, missing files, schema mismatches, episode
// tables that disagree with the data, timestamps outside a video).
#include "data/lerobot/dataset.h"

#include <gtest/gtest.h>

#include <fstream>
#include <functional>
#include <numeric>
#include <thread>

#include <nlohmann/json.hpp>

#include "data/lerobot/tables.h"
#include "io/parquet/reader.h"
#include "io/parquet/writer.h"
#include "lerobot_test_support.h"
#include "support/test_support.h"

namespace fibertune::testing {
namespace {

namespace fs = std::filesystem;
using Json = nlohmann::json;

const std::vector<int64_t> kLengths = {6, 8, 5};

// One dataset per test program, written once; tests that damage it work on a copy.
const fs::path& base_dataset() {
  struct Base {
    fs::path dir;
    Base() {
      dir = fs::temp_directory_path() / ("fibertune_lerobot_base_" + std::to_string(::getpid()));
      fs::remove_all(dir);
      fs::create_directories(dir);
      write_small_dataset(dir / "ds", kLengths);
    }
    ~Base() { fs::remove_all(dir); }
  };
  static const Base base;
  return base.dir;
}

// Rewrites the Parquet file at `path` with `edit` applied to each column by name.
void rewrite_parquet(const fs::path& path, const std::function<void(const std::string&, parquet::Column&)>& edit) {
  const auto reader = parquet::Reader::open(path);
  parquet::SchemaBuilder schema;
  std::vector<parquet::Column> columns;
  for (const auto& d : reader.schema()) {
    const auto type = d.type == parquet::PhysicalType::kFloat     ? parquet::ValueType::kFloat
                      : d.type == parquet::PhysicalType::kDouble  ? parquet::ValueType::kDouble
                      : d.type == parquet::PhysicalType::kInt64   ? parquet::ValueType::kInt64
                      : d.type == parquet::PhysicalType::kInt32   ? parquet::ValueType::kInt32
                      : d.type == parquet::PhysicalType::kBoolean ? parquet::ValueType::kBoolean
                                                                  : parquet::ValueType::kString;
    if (d.is_list())
      schema.list(d.path, type);
    else
      schema.column(d.path, type);
    columns.push_back(reader.read_column(d.path));
    edit(d.path, columns.back());
  }
  parquet::Writer writer(path, schema);
  writer.write_row_group(columns);
  writer.close();
}

void edit_info(const fs::path& root, const std::function<void(Json&)>& edit) {
  Json info;
  {
    std::ifstream in(root / "meta/info.json");
    info = Json::parse(in);
  }
  edit(info);
  std::ofstream(root / "meta/info.json") << info.dump(2);
}

class LeRobotDatasetTest : public TempDirTest {
 protected:
  void SetUp() override {
    FIBERTUNE_SKIP_WITHOUT_VIDEO();
    TempDirTest::SetUp();
  }

  // A fresh copy of the base dataset to damage.
  fs::path copy() {
    const auto out = dir_ / "ds";
    fs::copy(base_dataset() / "ds", out, fs::copy_options::recursive);
    return out;
  }

  const fs::path data_file = "data/chunk-000/file-000.parquet";
  const fs::path episodes_file = "meta/episodes/chunk-000/file-000.parquet";
  const fs::path video_file = "videos/" + kCamera + "/chunk-000/file-000.mp4";

  // Opening (and, when `frame` >= 0, reading that frame with the camera) fails with one line
  // containing every needle.
  void expect_error(const fs::path& root, const std::vector<std::string>& needles, int64_t frame = -1) {
    const auto message = error_of([&] {
      const auto ds = LeRobotDataset::open(root);
      if (frame >= 0) ds->get(frame, {}, {kCamera});
    });
    ASSERT_NE(message, "(no fibertune::Error)");
    EXPECT_EQ(message.find('\n'), std::string::npos) << message;
    for (const auto& n : needles) EXPECT_NE(message.find(n), std::string::npos) << "'" << n << "' not in: " << message;
  }
};

TEST_F(LeRobotDatasetTest, DeltaQueriesClampToTheEpisodeAndFlagPadding) {
  const auto ds = LeRobotDataset::open(base_dataset() / "ds");
  const auto ep1 = synthetic_episode(1, 8, "open the drawer", false).features.at("action");  // frames 6 .. 13
  // At the start of episode 1: two offsets before it repeat its first frame.
  auto s = ds->get(6, {{"action", {-2, -1, 0, 1, 2}}}, {});
  ASSERT_EQ(s.features.at("action").sizes(), (std::vector<int64_t>{5, 4}));
  EXPECT_TRUE(torch::equal(s.features.at("action"), ep1.index_select(0, torch::tensor({0, 0, 0, 1, 2}))));
  EXPECT_TRUE(torch::equal(s.is_pad.at("action_is_pad"), torch::tensor({1, 1, 0, 0, 0}).to(torch::kBool)));
  EXPECT_EQ(s.features.at("observation.state").sizes(), (std::vector<int64_t>{6})) << "no deltas: one frame";
  EXPECT_FALSE(s.is_pad.count("observation.state_is_pad"));
  // At its end: offsets past the last frame repeat it.
  s = ds->get(13, {{"action", {0, 1, 2}}}, {});
  EXPECT_TRUE(torch::equal(s.features.at("action"), ep1.index_select(0, torch::tensor({7, 7, 7}))));
  EXPECT_TRUE(torch::equal(s.is_pad.at("action_is_pad"), torch::tensor({0, 1, 1}).to(torch::kBool)));
  // pi0.5's 50-step chunk from frame 4 of episode 1: four real steps, then padding.
  std::vector<int64_t> chunk(50);
  std::iota(chunk.begin(), chunk.end(), 0);
  s = ds->get(10, {{"action", chunk}, {"observation.state", {0}}}, {});
  EXPECT_EQ(s.is_pad.at("action_is_pad").sum().item<int64_t>(), 46);
  EXPECT_TRUE(torch::equal(s.features.at("action")[49], ep1[7]));
  EXPECT_EQ(s.features.at("observation.state").sizes(), (std::vector<int64_t>{1, 6}));
  EXPECT_FALSE(s.is_pad.at("observation.state_is_pad").item<bool>());
}

TEST_F(LeRobotDatasetTest, BadQueriesAreErrors) {
  const auto ds = LeRobotDataset::open(base_dataset() / "ds");
  EXPECT_NE(error_of([&] { ds->get(19, {}, {}); }).find("frame 19 is out of range (19 frames)"), std::string::npos);
  EXPECT_NE(error_of([&] { ds->get(-1, {}, {}); }).find("out of range"), std::string::npos);
  EXPECT_NE(error_of([&] {
              ds->get(0, {{"reward", {0}}}, {});
            }).find("'reward', which is not a numeric feature"),
            std::string::npos);
  EXPECT_NE(error_of([&] { ds->get(0, {{kCamera, {0}}}, {}); }).find("not supported"), std::string::npos);
  EXPECT_NE(
      error_of([&] { ds->get(0, {}, {"observation.images.wrist"}); }).find("is not a camera (video or image feature)"),
      std::string::npos);
  EXPECT_NE(error_of([&] { ds->read_episode(3); }).find("no episode 3"), std::string::npos);
}

TEST_F(LeRobotDatasetTest, GetIsThreadSafe) {
  const auto ds = LeRobotDataset::open(base_dataset() / "ds");
  const int64_t n = ds->num_frames();
  const DeltaIndices deltas = {{"action", {0, 1, 2, 3}}};
  std::vector<FrameSample> want;
  for (int64_t i = 0; i < n; ++i) want.push_back(ds->get(i, deltas, {kCamera}));
  std::vector<int> mismatches(4, 0);
  std::vector<std::string> errors(4);
  std::vector<std::thread> threads;
  for (int t = 0; t < 4; ++t)
    threads.emplace_back([&, t] {
      try {
        for (int round = 0; round < 3; ++round)
          for (int64_t k = 0; k < n; ++k) {
            const int64_t i = (k * (2 * t + 3) + round) % n;  // a different order per thread
            const auto s = ds->get(i, deltas, {kCamera});
            if (!torch::equal(s.cameras.at(kCamera), want[i].cameras.at(kCamera)) ||
                !torch::equal(s.features.at("action"), want[i].features.at("action")) || s.task != want[i].task)
              ++mismatches[t];
          }
      } catch (const std::exception& e) {
        errors[t] = e.what();
      }
    });
  for (auto& th : threads) th.join();
  for (int t = 0; t < 4; ++t) {
    EXPECT_EQ(mismatches[t], 0) << "thread " << t;
    EXPECT_EQ(errors[t], "") << "thread " << t;
  }
}

TEST_F(LeRobotDatasetTest, MissingOrCorruptMetadata) {
  auto root = copy();
  fs::remove(root / "meta/info.json");
  expect_error(root, {"meta/info.json", "cannot open"});
  fs::remove_all(root);
  root = copy();
  write_bytes(root / "meta/info.json", read_bytes(root / "meta/info.json").substr(0, 100));
  expect_error(root, {"meta/info.json", "not valid JSON"});
  fs::remove_all(root);
  root = copy();
  fs::remove(root / "meta/tasks.parquet");
  expect_error(root, {"meta/tasks.parquet", "missing"});
  fs::remove_all(root);
  root = copy();
  write_bytes(root / "meta/stats.json", "{\"action\": {\"mean\": [1, ");
  expect_error(root, {"meta/stats.json", "not valid JSON"});
  fs::remove_all(root);
  root = copy();
  write_bytes(root / episodes_file, read_bytes(root / episodes_file).substr(0, 200));
  expect_error(root, {"parquet: ", episodes_file.string()});
}

TEST_F(LeRobotDatasetTest, PathTemplatesCannotReachOutsideTheDataset) {
  const auto with_info = [&](const std::string& field, const std::string& value) {
    auto root = copy();
    Json info = Json::parse(read_bytes(root / "meta/info.json"));
    info[field] = value;
    write_bytes(root / "meta/info.json", info.dump());
    return root;
  };
  auto root = with_info("data_path", "../../{chunk_index}/{file_index}.parquet");
  expect_error(root, {"episode 0 data file", "climbs out with '..'"});
  fs::remove_all(root);
  root = with_info("video_path", "/etc/{video_key}/{chunk_index}-{file_index}.mp4");
  expect_error(root, {"episode 0 video", "is absolute"});
  fs::remove_all(root);
  // A width from the file would size the expanded name: 2e9 zeros.
  root = with_info("data_path", "data/{chunk_index:02000000000d}/{file_index}.parquet");
  expect_error(root, {"path template", "over 20 digits"});
  fs::remove_all(root);
  // A symbolic link inside the dataset that leads out of it.
  root = copy();
  fs::rename(root / "data", root / "data.real");
  fs::create_directory_symlink(fs::absolute(root / "data.real"), root / "data");
  EXPECT_NO_THROW(LeRobotDataset::open(root));  // absolute, but it stays inside
  fs::remove(root / "data");
  const auto outside = fs::path(root.string() + "-outside");
  fs::rename(root / "data.real", outside);
  fs::create_directory_symlink(outside, root / "data");
  expect_error(root, {"leads outside", "through a symbolic link"});
  fs::remove_all(outside);
}

TEST_F(LeRobotDatasetTest, TruncatedOrMissingDataFile) {
  auto root = copy();
  const auto bytes = read_bytes(root / data_file);
  write_bytes(root / data_file, bytes.substr(0, bytes.size() / 2));
  expect_error(root, {"parquet: ", data_file.string()});
  fs::remove(root / data_file);
  expect_error(root, {"data file " + data_file.string() + " is missing"});
}

TEST_F(LeRobotDatasetTest, SchemaMismatchesNameFileColumnAndBothSides) {
  auto root = copy();
  edit_info(root, [](Json& info) { info["features"]["observation.state"]["dtype"] = "float64"; });
  expect_error(root, {data_file.string(), "column 'observation.state' is FLOAT but info.json declares float64"});
  edit_info(root, [](Json& info) {
    info["features"]["observation.state"]["dtype"] = "float32";
    info["features"]["observation.state"]["shape"] = {7};
  });
  expect_error(root,
               {data_file.string(), "column 'observation.state' row 0 has 6 values", "info.json declares shape [7]"});
  edit_info(root, [](Json& info) {
    info["features"]["observation.state"]["shape"] = {6};
    info["features"]["observation.velocity"] = {{"dtype", "float32"}, {"shape", {6}}, {"names", nullptr}};
  });
  expect_error(root, {data_file.string(), "missing column 'observation.velocity' declared in info.json"});
  edit_info(root, [](Json& info) {
    info["features"].erase("observation.velocity");
    info["features"]["frame_index"]["shape"] = {2};
  });
  expect_error(root, {data_file.string(), "column 'frame_index' is a flat column", "shape [2]"});
}

TEST_F(LeRobotDatasetTest, CorruptedIndexColumn) {
  const auto root = copy();
  rewrite_parquet(root / data_file, [](const std::string& name, parquet::Column& c) {
    if (name == "index") std::get<std::vector<int64_t>>(c.values)[3] = 2;  // a repeated index
  });
  expect_error(root, {data_file.string(), "row 3: index 2 is repeated (first at row 2)"});
}

TEST_F(LeRobotDatasetTest, WrongFrameIndexInTheData) {
  const auto root = copy();
  rewrite_parquet(root / data_file, [](const std::string& name, parquet::Column& c) {
    if (name == "frame_index") std::get<std::vector<int64_t>>(c.values)[8] = 5;
  });
  expect_error(root, {"episode 1: frame 8", "has frame_index 5, expected 2"});
}

TEST_F(LeRobotDatasetTest, EpisodeTablePointingOutsideTheData) {
  const auto root = copy();
  auto episodes = read_episodes_parquet(root / episodes_file, {kCamera});
  episodes[2].to = 25;
  episodes[2].length = 25 - episodes[2].from;
  write_episodes_parquet(root / episodes_file, episodes, {kCamera}, {});
  expect_error(root, {"episode 2", "dataset_to_index 25 point outside the data (19 frames)"});
  episodes[2].to = 19;
  episodes[2].length = 7;
  write_episodes_parquet(root / episodes_file, episodes, {kCamera}, {});
  expect_error(root, {"episode 2: length 7 but dataset_from_index 14 / dataset_to_index 19 span 5 frames"});
}

TEST_F(LeRobotDatasetTest, TimestampOutsideTheVideo) {
  const auto root = copy();
  auto episodes = read_episodes_parquet(root / episodes_file, {kCamera});
  episodes[2].videos[kCamera].from_timestamp += 10;
  write_episodes_parquet(root / episodes_file, episodes, {kCamera}, {});
  const auto ds = LeRobotDataset::open(root);
  EXPECT_NO_THROW(ds->get(14, {}, {}));  // the numbers are fine
  expect_error(root, {video_file.string(), "episode 2, frame 0"}, 14);
}

TEST_F(LeRobotDatasetTest, MissingOrCorruptVideo) {
  auto root = copy();
  fs::remove(root / video_file);
  expect_error(root, {video_file.string(), "missing"});
  fs::remove_all(root);
  root = copy();
  const auto bytes = read_bytes(root / video_file);
  write_bytes(root / video_file, bytes.substr(0, bytes.size() / 3));
  expect_error(root, {video_file.string()}, 0);
  write_bytes(root / video_file, std::string(4096, 'x'));
  expect_error(root, {video_file.string()}, 0);
}

TEST_F(LeRobotDatasetTest, DamagedBytesGiveErrorsNeverCrashes) {
  // Overwrite a byte at many offsets of each metadata and data file; each variant either opens
  // (the damage hit a value) or fails with a fibertune::Error, never anything else.
  const auto root = copy();
  for (const fs::path& rel : std::vector<fs::path>{data_file, episodes_file, fs::path("meta/tasks.parquet"),
                                                   fs::path("meta/info.json"), video_file}) {
    const auto original = read_bytes(root / rel);
    for (size_t k = 0; k < 24; ++k) {
      auto damaged = original;
      const size_t at = (k * 7919) % damaged.size();
      damaged[at] = static_cast<char>(damaged[at] ^ (0x5a + k));
      write_bytes(root / rel, damaged);
      const auto message = error_of([&] {
        const auto ds = LeRobotDataset::open(root);
        ds->get(0, {{"action", {0, 1}}}, {kCamera});
      });
      EXPECT_EQ(message.find("not a fibertune::Error"), std::string::npos) << rel << " @" << at << ": " << message;
      EXPECT_EQ(message.find('\n'), std::string::npos) << message;
    }
    write_bytes(root / rel, original);
  }
}

}  // namespace
}  // namespace fibertune::testing
