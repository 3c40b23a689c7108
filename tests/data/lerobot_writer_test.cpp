// The LeRobot v3.0 writer: round trips through the reader, the v3.0 file layout and columns,
// statistics, file rolling, atomic appearance and validation of every episode.
#include "data/lerobot/writer.h"

#include <gtest/gtest.h>

#include <fstream>
#include <numeric>
#include <set>

#include <nlohmann/json.hpp>

#include "data/lerobot/dataset.h"
#include "data/lerobot/episode_stats.h"
#include "io/parquet/reader.h"
#include "io/video/decoder.h"
#include "lerobot_test_support.h"
#include "support/test_support.h"

namespace fibertune::testing {
namespace {

namespace fs = std::filesystem;

class LeRobotWriterTest : public TempDirTest {
 protected:
  void SetUp() override {
    FIBERTUNE_SKIP_WITHOUT_VIDEO();  // the datasets here have a camera
    TempDirTest::SetUp();
  }
  fs::path out() const { return dir_ / "ds"; }

  std::set<std::string> files_under(const fs::path& root) const {
    std::set<std::string> out;
    for (const auto& e : fs::recursive_directory_iterator(root))
      if (e.is_regular_file()) out.insert(e.path().lexically_relative(root).string());
    return out;
  }
};

TEST_F(LeRobotWriterTest, RoundTripReturnsTheSameNumbersStringsAndFrames) {
  const std::vector<int64_t> lengths = {7, 5, 9};
  write_small_dataset(out(), lengths);
  const auto ds = LeRobotDataset::open(out());
  EXPECT_EQ(ds->info().version, LeRobotVersion::kV30);
  ASSERT_EQ(ds->num_episodes(), 3);
  EXPECT_EQ(ds->num_frames(), 21);
  EXPECT_EQ(ds->tasks(), (std::vector<std::string>{"pick up the red block", "open the drawer"}));
  EXPECT_EQ(ds->camera_keys(), std::vector<std::string>{kCamera});
  int64_t from = 0;
  for (int64_t k = 0; k < 3; ++k) {
    const auto want = synthetic_episode(k, lengths[k], k % 2 == 0 ? "pick up the red block" : "open the drawer");
    EXPECT_EQ(ds->episodes()[k].from, from);
    EXPECT_EQ(ds->episodes()[k].to, from + lengths[k]);
    const auto got = ds->read_episode(k);
    EXPECT_EQ(got.task, want.task);
    ASSERT_EQ(got.features.size(), 2u);
    for (const auto& [key, t] : want.features) {
      ASSERT_TRUE(got.features.count(key)) << key;
      EXPECT_EQ(got.features.at(key).scalar_type(), torch::kFloat) << key;
      EXPECT_TRUE(torch::equal(got.features.at(key), t)) << key;
    }
    const auto& frames = got.cameras.at(kCamera);
    ASSERT_EQ(frames.sizes(), want.cameras.at(kCamera).sizes());
    for (int64_t i = 0; i < lengths[k]; ++i)
      EXPECT_GE(psnr(frames[i], want.cameras.at(kCamera)[i]), 35.0) << "episode " << k << " frame " << i;
    for (int64_t i = 0; i < lengths[k]; ++i) {
      const auto s = ds->get(from + i, {}, {kCamera});
      EXPECT_EQ(s.index, from + i);
      EXPECT_EQ(s.episode_index, k);
      EXPECT_EQ(s.frame_index, i);
      EXPECT_EQ(s.timestamp, static_cast<double>(static_cast<float>(i / 30.0)));
      EXPECT_EQ(s.task, want.task);
      EXPECT_TRUE(torch::equal(s.features.at("action"), want.features.at("action")[i]));
      // The decoded frame is the one asked for, not a neighbour.
      const auto& picture = s.cameras.at(kCamera);
      const double right = psnr(picture, want.cameras.at(kCamera)[i]);
      if (i + 1 < lengths[k]) {
        EXPECT_GT(right, psnr(picture, want.cameras.at(kCamera)[i + 1]) + 3);
      }
      if (i > 0) {
        EXPECT_GT(right, psnr(picture, want.cameras.at(kCamera)[i - 1]) + 3);
      }
    }
    from += lengths[k];
  }
}

TEST_F(LeRobotWriterTest, WritesManyEpisodesPerFileWithContinuingTimestamps) {
  write_small_dataset(out(), {7, 5, 9});
  EXPECT_EQ(files_under(out()),
            (std::set<std::string>{"meta/info.json", "meta/stats.json", "meta/tasks.parquet",
                                   "meta/episodes/chunk-000/file-000.parquet", "data/chunk-000/file-000.parquet",
                                   "videos/" + kCamera + "/chunk-000/file-000.mp4"}));
  EXPECT_FALSE(fs::exists(dir_ / "ds.partial"));
  const auto ds = LeRobotDataset::open(out());
  const double starts[] = {0, 7 / 30.0, 12 / 30.0};
  for (int64_t k = 0; k < 3; ++k) {
    const auto& v = ds->episode(k).videos.at(kCamera);
    EXPECT_DOUBLE_EQ(v.from_timestamp, starts[k]);
    EXPECT_DOUBLE_EQ(v.to_timestamp, starts[k] + ds->episode(k).length / 30.0);
    EXPECT_EQ(v.file, out() / "videos" / kCamera / "chunk-000" / "file-000.mp4");
  }
  EXPECT_EQ(video::Decoder(ds->episode(0).videos.at(kCamera).file).info().frame_count, 21);
}

TEST_F(LeRobotWriterTest, RollsDataAndVideoFilesBySizeAndChunks) {
  LeRobotWriterOptions options;
  options.data_files_size_in_mb = 1e-6;  // every episode passes it: one file each
  options.video_files_size_in_mb = 1e-6;
  options.chunks_size = 2;
  write_small_dataset(out(), {4, 3, 5}, options);
  const auto files = files_under(out());
  for (const char* f :
       {"data/chunk-000/file-000.parquet", "data/chunk-000/file-001.parquet", "data/chunk-001/file-000.parquet"})
    EXPECT_TRUE(files.count(f)) << f;
  EXPECT_TRUE(files.count("videos/" + kCamera + "/chunk-001/file-000.mp4"));
  const auto ds = LeRobotDataset::open(out());
  EXPECT_EQ(ds->episode(2).data_file, out() / "data/chunk-001/file-000.parquet");
  for (int64_t k = 0; k < 3; ++k) EXPECT_EQ(ds->episode(k).videos.at(kCamera).from_timestamp, 0.0);
  const auto last = ds->read_episode(2);
  const auto want = synthetic_episode(2, 5, "pick up the red block");
  EXPECT_TRUE(torch::equal(last.features.at("observation.state"), want.features.at("observation.state")));
  EXPECT_GE(psnr(last.cameras.at(kCamera), want.cameras.at(kCamera)), 35.0);
  // The data file of episode 1 holds only its rows.
  EXPECT_EQ(parquet::Reader::open(out() / "data/chunk-000/file-001.parquet").num_rows(), 3);
}

TEST_F(LeRobotWriterTest, ColumnsAndDtypesAreLeRobots) {
  write_small_dataset(out(), {4, 3});
  const auto data = parquet::Reader::open(out() / "data/chunk-000/file-000.parquet");
  struct Want {
    const char* name;
    parquet::PhysicalType type;
    bool list;
  };
  for (const Want& w :
       {Want{"observation.state", parquet::PhysicalType::kFloat, true},
        Want{"action", parquet::PhysicalType::kFloat, true}, Want{"timestamp", parquet::PhysicalType::kFloat, false},
        Want{"frame_index", parquet::PhysicalType::kInt64, false},
        Want{"episode_index", parquet::PhysicalType::kInt64, false},
        Want{"index", parquet::PhysicalType::kInt64, false},
        Want{"task_index", parquet::PhysicalType::kInt64, false}}) {
    ASSERT_TRUE(data.has_column(w.name)) << w.name;
    EXPECT_EQ(data.column(w.name).type, w.type) << w.name;
    EXPECT_EQ(data.column(w.name).is_list(), w.list) << w.name;
  }
  EXPECT_EQ(data.schema().size(), 7u) << "no camera columns in the data file";
  EXPECT_EQ(data.row_groups().size(), 2u) << "one row group per episode";

  const auto episodes = parquet::Reader::open(out() / "meta/episodes/chunk-000/file-000.parquet");
  EXPECT_EQ(episodes.num_rows(), 2);
  const std::string v = "videos/" + kCamera + "/";
  for (const std::string& name : std::vector<std::string>{
           "episode_index", "tasks", "length", "data/chunk_index", "data/file_index", "dataset_from_index",
           "dataset_to_index", v + "chunk_index", v + "file_index", v + "from_timestamp", v + "to_timestamp",
           "meta/episodes/chunk_index", "meta/episodes/file_index", std::string("stats/action/mean"),
           std::string("stats/action/q99"), std::string("stats/action/count"), "stats/" + kCamera + "/std",
           std::string("stats/timestamp/max")})
    EXPECT_TRUE(episodes.has_column(name)) << name;
  EXPECT_EQ(episodes.column(v + "from_timestamp").type, parquet::PhysicalType::kDouble);
  EXPECT_TRUE(episodes.column("tasks").is_list());
  const auto to = episodes.read_column("dataset_to_index").get<int64_t>();
  EXPECT_EQ(to, (std::vector<int64_t>{4, 7}));

  const auto tasks = parquet::Reader::open(out() / "meta/tasks.parquet");
  EXPECT_EQ(tasks.read_column("task").get<std::string>(),
            (std::vector<std::string>{"pick up the red block", "open the drawer"}));
  EXPECT_EQ(tasks.read_column("task_index").get<int64_t>(), (std::vector<int64_t>{0, 1}));
  bool pandas_index = false;
  for (const auto& kv : tasks.key_value_metadata())
    if (kv.key == "pandas" && kv.value)
      pandas_index = nlohmann::json::parse(*kv.value)["index_columns"] == nlohmann::json{"task"};
  EXPECT_TRUE(pandas_index) << "pd.read_parquet must see `task` as the index";
}

TEST_F(LeRobotWriterTest, InfoJsonDescribesTheDataset) {
  LeRobotWriterOptions options;
  options.robot_type = "so101";
  write_small_dataset(out(), {4, 3, 2}, options);
  std::ifstream in(out() / "meta/info.json");
  const auto info = nlohmann::json::parse(in);
  EXPECT_EQ(info["codebase_version"], "v3.0");
  EXPECT_EQ(info["robot_type"], "so101");
  EXPECT_EQ(info["total_episodes"], 3);
  EXPECT_EQ(info["total_frames"], 9);
  EXPECT_EQ(info["total_tasks"], 2);
  EXPECT_EQ(info["fps"], 30);
  EXPECT_EQ(info["splits"]["train"], "0:3");
  EXPECT_EQ(info["data_path"], "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet");
  EXPECT_EQ(info["video_path"], "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4");
  const auto& cam = info["features"][kCamera];
  EXPECT_EQ(cam["dtype"], "video");
  EXPECT_EQ(cam["shape"], (nlohmann::json{kHeight, kWidth, 3}));
  EXPECT_EQ(cam["names"], (nlohmann::json{"height", "width", "channels"}));
  EXPECT_EQ(cam["info"]["video.codec"], "av1");
  EXPECT_EQ(cam["info"]["video.pix_fmt"], "yuv420p");
  EXPECT_EQ(cam["info"]["video.height"], kHeight);
  for (const char* key : {"timestamp", "frame_index", "episode_index", "index", "task_index"})
    EXPECT_TRUE(info["features"].contains(key)) << key;
  EXPECT_EQ(info["features"]["timestamp"]["dtype"], "float32");
  EXPECT_EQ(info["features"]["index"]["dtype"], "int64");
}

TEST_F(LeRobotWriterTest, StatisticsAggregateThePerEpisodeOnes) {
  const std::vector<int64_t> lengths = {6, 4, 5};
  write_small_dataset(out(), lengths);
  const auto ds = LeRobotDataset::open(out());
  const auto& stats = ds->stats();
  std::vector<torch::Tensor> states, pictures;
  for (int64_t k = 0; k < 3; ++k) {
    const auto e = synthetic_episode(k, lengths[k], "x");
    states.push_back(e.features.at("observation.state").to(torch::kDouble));
    pictures.push_back(e.cameras.at(kCamera).to(torch::kDouble) / 255.0);
  }
  const auto all = torch::cat(states);
  const auto& s = stats.at("observation.state");
  for (const auto& name : stat_names()) EXPECT_TRUE(stat_by_name(s, name).defined()) << name;
  EXPECT_TRUE(torch::allclose(s.mean, all.mean(0), 1e-12, 1e-9));
  EXPECT_TRUE(torch::allclose(s.std, all.std(0, false), 1e-9, 1e-9));
  EXPECT_TRUE(torch::equal(s.min, std::get<0>(all.min(0))));
  EXPECT_TRUE(torch::equal(s.max, std::get<0>(all.max(0))));
  EXPECT_EQ(s.count.item<double>(), 15);
  // Episodes under 100 frames have every frame sampled: the image mean is the exact one.
  const auto& c = stats.at(kCamera);
  EXPECT_EQ(c.mean.sizes(), (std::vector<int64_t>{3, 1, 1}));
  const auto pixels = torch::cat(pictures).reshape({-1, 3});
  EXPECT_TRUE(torch::allclose(c.mean.reshape({3}), pixels.mean(0), 1e-9, 1e-9));
  EXPECT_TRUE(torch::allclose(c.max.reshape({3}), std::get<0>(pixels.max(0))));
  for (const char* key : {"timestamp", "frame_index", "episode_index", "index", "task_index"})
    EXPECT_TRUE(stats.count(key)) << key;
  EXPECT_EQ(stats.at("index").max.item<double>(), 14);
  EXPECT_EQ(stats.at("episode_index").mean.item<double>(), (0 * 6 + 1 * 4 + 2 * 5) / 15.0);
}

TEST(LeRobotEpisodeStats, SamplesFramesAsLeRobotDoes) {
  // Reference values from LeRobot's sample_indices (np.round(np.linspace(...))).
  EXPECT_EQ(image_stats_sample_indices(1), std::vector<int64_t>{0});
  EXPECT_EQ(image_stats_sample_indices(5), (std::vector<int64_t>{0, 1, 2, 3, 4}));
  const auto thousand = image_stats_sample_indices(1000);
  ASSERT_EQ(thousand.size(), 177u);
  EXPECT_EQ(std::vector<int64_t>(thousand.begin(), thousand.begin() + 8),
            (std::vector<int64_t>{0, 6, 11, 17, 23, 28, 34, 40}));
  EXPECT_EQ(std::accumulate(thousand.begin(), thousand.end(), int64_t{0}), 88412);
  const auto big = image_stats_sample_indices(12345);
  ASSERT_EQ(big.size(), 1171u);
  EXPECT_EQ(big.back(), 12344);
  EXPECT_EQ(std::accumulate(big.begin(), big.end(), int64_t{0}), 7227412);
  // Frames of 300 pixels or more are strided to about 150.
  const auto samples = image_stats_samples(torch::zeros({3, 320, 640, 3}, torch::kByte));
  EXPECT_EQ(samples.sizes(), (std::vector<int64_t>{3, 3, 80, 160}));
}

TEST_F(LeRobotWriterTest, DestroyedWithoutFinishLeavesNothing) {
  {
    LeRobotWriter writer(out(), small_features());
    writer.add_episode(synthetic_episode(0, 4, "a"));
    EXPECT_TRUE(fs::exists(dir_ / "ds.partial"));
  }
  EXPECT_FALSE(fs::exists(out()));
  EXPECT_FALSE(fs::exists(dir_ / "ds.partial"));
  EXPECT_TRUE(fs::is_empty(dir_));
}

TEST_F(LeRobotWriterTest, ExceptionWhileRecordingLeavesNothing) {
  try {
    LeRobotWriter writer(out(), small_features());
    writer.add_episode(synthetic_episode(0, 4, "a"));
    throw std::runtime_error("the robot disconnected");
  } catch (const std::runtime_error&) {}
  EXPECT_TRUE(fs::is_empty(dir_));
}

TEST_F(LeRobotWriterTest, RejectsABadEpisodeAndKeepsTheGoodOnes) {
  LeRobotWriter writer(out(), small_features());
  writer.add_episode(synthetic_episode(0, 4, "a"));
  auto missing = synthetic_episode(1, 3, "b");
  missing.features.erase("action");
  EXPECT_NE(error_of([&] { writer.add_episode(missing); }).find("episode 1: feature 'action' is missing"),
            std::string::npos);
  auto wrong_dtype = synthetic_episode(1, 3, "b");
  wrong_dtype.features["action"] = wrong_dtype.features["action"].to(torch::kDouble);
  EXPECT_NE(error_of([&] { writer.add_episode(wrong_dtype); }).find("'action' is Double but is declared float32"),
            std::string::npos);
  auto wrong_shape = synthetic_episode(1, 3, "b");
  wrong_shape.features["observation.state"] = torch::zeros({3, 5});
  EXPECT_NE(
      error_of([&] { writer.add_episode(wrong_shape); }).find("'observation.state' has shape [3, 5], expected [3, 6]"),
      std::string::npos);
  auto extra = synthetic_episode(1, 3, "b");
  extra.features["reward"] = torch::zeros({3});
  EXPECT_NE(error_of([&] { writer.add_episode(extra); }).find("feature 'reward' is not declared"), std::string::npos);
  auto camera = synthetic_episode(1, 3, "b");
  camera.cameras[kCamera] = torch::zeros({3, 32, 32, 3}, torch::kByte);
  EXPECT_NE(error_of([&] { writer.add_episode(camera); }).find("camera '" + kCamera + "' has shape [3, 32, 32, 3]"),
            std::string::npos);
  auto ragged = synthetic_episode(1, 3, "b");
  ragged.features["action"] = torch::zeros({2, 4});
  EXPECT_NE(error_of([&] { writer.add_episode(ragged); }).find("episode 1: "), std::string::npos);
  auto no_task = synthetic_episode(1, 3, "");
  EXPECT_NE(error_of([&] { writer.add_episode(no_task); }).find("empty task"), std::string::npos);
  writer.add_episode(synthetic_episode(1, 3, "b"));
  EXPECT_EQ(writer.episodes_written(), 2);
  EXPECT_EQ(writer.frames_written(), 7);
  writer.finish();
  const auto ds = LeRobotDataset::open(out());
  EXPECT_EQ(ds->num_frames(), 7);
  EXPECT_EQ(ds->tasks(), (std::vector<std::string>{"a", "b"}));
}

TEST_F(LeRobotWriterTest, RejectsBadDeclarations) {
  fs::create_directories(out());
  EXPECT_NE(error_of([&] { LeRobotWriter(out(), small_features()); }).find("already exists"), std::string::npos);
  fs::remove(out());
  auto twice = small_features();
  twice.push_back(twice.front());
  EXPECT_NE(error_of([&] { LeRobotWriter(out(), twice); }).find("'observation.state' is declared twice"),
            std::string::npos);
  auto odd = small_features();
  odd.back().shape = {65, 64, 3};
  EXPECT_NE(error_of([&] { LeRobotWriter(out(), odd); }).find("even width and height"), std::string::npos);
  auto small = small_features();
  small.back().shape = {48, 64, 3};
  EXPECT_NE(error_of([&] { LeRobotWriter(out(), small); }).find("SVT-AV1 encodes 64x64 and larger"), std::string::npos);
  auto reserved = small_features();
  reserved.push_back({"index", FeatureType::kInt64, {1}, {}, nullptr});
  EXPECT_NE(error_of([&] { LeRobotWriter(out(), reserved); }).find("default column"), std::string::npos);
  auto matrix = small_features();
  matrix.push_back({"observation.matrix", FeatureType::kFloat32, {2, 2}, {}, nullptr});
  EXPECT_NE(error_of([&] { LeRobotWriter(out(), matrix); }).find("more than one dimension"), std::string::npos);
  EXPECT_FALSE(fs::exists(out()));
  EXPECT_FALSE(fs::exists(dir_ / "ds.partial"));
  LeRobotWriter empty(out(), small_features());
  EXPECT_NE(error_of([&] { empty.finish(); }).find("no episodes"), std::string::npos);
}

TEST_F(LeRobotWriterTest, CameraKeysStayFileNames) {
  // A key from a stranger's info.json names the camera's video folder.
  auto climbing = small_features();
  climbing.back().key = "k/../../../../X";
  EXPECT_NE(error_of([&] { LeRobotWriter(out(), climbing); }).find("climbs out with '..'"), std::string::npos);
  auto nested = small_features();
  nested.back().key = "front/left";
  EXPECT_NE(error_of([&] { LeRobotWriter(out(), nested); }).find("must be a single file name"), std::string::npos);
  EXPECT_TRUE(fs::is_empty(dir_));
}

TEST_F(LeRobotWriterTest, ReplacesItsOwnLeftoverButNotSomebodysFolder) {
  const auto partial = dir_ / "ds.partial";
  fs::create_directories(partial);
  write_bytes(partial / "notes.txt", "not a dataset");
  EXPECT_NE(
      error_of([&] { LeRobotWriter(out(), small_features()); }).find("is not an unfinished dataset of this writer"),
      std::string::npos);
  EXPECT_EQ(read_bytes(partial / "notes.txt"), "not a dataset");

  fs::remove_all(partial);
  fs::create_directories(partial / "meta");
  write_bytes(partial / ".fibertune-partial", "");  // what an interrupted writer leaves
  LeRobotWriter writer(out(), small_features());
  writer.add_episode(synthetic_episode(0, 4, "a"));
  writer.finish();
  EXPECT_FALSE(fs::exists(partial));
  EXPECT_FALSE(fs::exists(out() / ".fibertune-partial"));
  EXPECT_EQ(LeRobotDataset::open(out())->num_frames(), 4);
}

TEST_F(LeRobotWriterTest, ScalarAndIntegerFeaturesRoundTrip) {
  auto features = small_features(false);
  features.push_back({"observation.gripper", FeatureType::kFloat32, {1}, {}, nullptr});
  features.push_back({"next.done", FeatureType::kBool, {1}, {}, nullptr});
  features.push_back({"observation.count", FeatureType::kInt64, {3}, {}, nullptr});
  LeRobotWriter writer(out(), features);
  auto e = synthetic_episode(0, 5, "a", false);
  e.features["observation.gripper"] = torch::linspace(0, 1, 5);  // [T] for a shape-[1] feature
  e.features["next.done"] = torch::tensor({0, 0, 0, 0, 1}, torch::kBool).view({5, 1});
  e.features["observation.count"] = torch::arange(15, torch::kLong).view({5, 3}) - 7;
  writer.add_episode(e);
  writer.finish();
  const auto data = parquet::Reader::open(out() / "data/chunk-000/file-000.parquet");
  EXPECT_FALSE(data.column("observation.gripper").is_list()) << "shape [1] is a flat Value column";
  EXPECT_EQ(data.column("next.done").type, parquet::PhysicalType::kBoolean);
  const auto ds = LeRobotDataset::open(out());
  EXPECT_TRUE(ds->camera_keys().empty());
  const auto got = ds->read_episode(0);
  EXPECT_TRUE(torch::equal(got.features.at("observation.gripper"), e.features["observation.gripper"].view({5, 1})));
  EXPECT_TRUE(torch::equal(got.features.at("next.done"), e.features["next.done"]));
  EXPECT_TRUE(torch::equal(got.features.at("observation.count"), e.features["observation.count"]));
  EXPECT_EQ(ds->get(4, {}, {}).features.at("next.done").item<bool>(), true);
}

}  // namespace
}  // namespace fibertune::testing
