// LIBERO and CALVIN sources: files written by h5py / NumPy (tests/fixtures/sources/
// make_fixtures.py) and variants built here with libhdf5's C API and io/numpy's writers,
// read into Episodes with their values, image orientation, task text and bad-input errors.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "core/error.h"
#include "data/lerobot/dataset.h"
#include "data/lerobot/verify.h"
#include "data/sources/calvin.h"
#include "data/sources/convert.h"
#include "data/sources/lerobot_v21.h"
#include "data/sources/libero.h"
#include "io/hdf5/hdf5.h"
#include "io/numpy/npz.h"
#include "support/npz_writer.h"
#include "support/test_support.h"
#if FIBERTUNE_TEST_HAVE_HDF5
#include "../io/hdf5/hdf5_writer.h"
#endif

namespace fibertune {
namespace {

namespace fs = std::filesystem;
using testing::expect_error;
using testing::TempDirTest;

const fs::path kFixtures = fs::path(FIBERTUNE_TEST_DATA_DIR) / "sources";
const fs::path kLiberoFixture = kFixtures / "libero" / "pick_up_the_red_block_demo.hdf5";

// ---------------------------------------------------------------------------------------
// LIBERO

class LiberoTest : public TempDirTest {
 protected:
  void SetUp() override {
    TempDirTest::SetUp();
    if (!hdf5::available()) GTEST_SKIP() << "fibertune was built without libhdf5 (Debian: libhdf5-dev)";
  }
};

TEST(LiberoTaskText, FileNamesLoseSceneWordsAndTheDemoSuffix) {
  EXPECT_EQ(libero_task_from_file_name("KITCHEN_SCENE3_turn_on_the_stove_demo.hdf5"), "turn on the stove");
  EXPECT_EQ(libero_task_from_file_name(
                "/x/LIVING_ROOM_SCENE2_put_both_the_alphabet_soup_and_the_tomato_sauce_in_the_basket_demo.hdf5"),
            "put both the alphabet soup and the tomato sauce in the basket");
  EXPECT_EQ(libero_task_from_file_name("pick_up_the_black_bowl_demo.hdf5"), "pick up the black bowl");
  EXPECT_EQ(libero_task_from_file_name("open_the_top_drawer.h5"), "open the top drawer");
}

// The fixture's formulas (make_fixtures.py), stored orientation.
int stored_agentview(int t, int d, int y, int x, int c) {
  if (y == 0 && x == 0) return c == 0 ? 255 : 0;
  return (40 * t + 5 * y + 3 * x + 60 * c + d) % 256;
}
int stored_wrist(int t, int d, int y, int x, int c) {
  if (y == 0 && x == 0) return c == 1 ? 255 : 0;
  return (20 * t + 2 * y + 7 * x + 30 * c + d) % 256;
}

TEST_F(LiberoTest, H5pyFileBecomesUprightEpisodesWithLeRobotKeys) {
  const LiberoSource source(kLiberoFixture);
  ASSERT_EQ(source.num_episodes(), 2);
  EXPECT_EQ(source.file_tasks(), (std::vector<std::string>{"pick up the red block and place it in the basket"}));
  const auto& f = source.features();
  ASSERT_EQ(f.size(), 4u);
  EXPECT_EQ(f[0].key, "observation.images.image");
  EXPECT_EQ(f[0].type, FeatureType::kVideo);
  EXPECT_EQ(f[0].shape, (std::vector<int64_t>{16, 12, 3}));
  EXPECT_EQ(f[1].key, "observation.images.image2");
  EXPECT_EQ(f[2].key, "observation.state");
  EXPECT_EQ(f[2].shape, (std::vector<int64_t>{8}));
  EXPECT_EQ(f[3].key, "action");
  EXPECT_EQ(f[3].shape, (std::vector<int64_t>{7}));
  EXPECT_NE(source.describe(1).find("data/demo_1"), std::string::npos);

  const int H = 16, W = 12;
  for (int d = 0; d < 2; ++d) {
    const Episode e = source.read_episode(d);
    const int T = d == 0 ? 4 : 3;
    ASSERT_EQ(e.length(), T);
    EXPECT_EQ(e.task, "pick up the red block and place it in the basket");
    const auto state = e.features.at("observation.state");
    const auto action = e.features.at("action");
    ASSERT_EQ(state.scalar_type(), torch::kFloat);
    for (int t = 0; t < T; ++t) {
      for (int j = 0; j < 8; ++j)
        EXPECT_EQ(state[t][j].item<float>(), static_cast<float>(d + 0.1 * t + 0.01 * j)) << d << " " << t << " " << j;
      for (int j = 0; j < 7; ++j)
        EXPECT_EQ(action[t][j].item<float>(), static_cast<float>(0.1 * (d + 1) + 0.01 * t + 0.001 * j));
    }
    const auto image = e.cameras.at("observation.images.image");
    const auto wrist = e.cameras.at("observation.images.image2");
    ASSERT_EQ(image.sizes(), torch::IntArrayRef({T, H, W, 3}));
    // Rotated 180 degrees: the stored top-left marker is now bottom-right, every pixel
    // (y, x) shows stored (H-1-y, W-1-x).
    auto acc = image.accessor<uint8_t, 4>();
    auto wacc = wrist.accessor<uint8_t, 4>();
    for (int t = 0; t < T; ++t) {
      EXPECT_EQ(acc[t][H - 1][W - 1][0], 255);
      EXPECT_EQ(acc[t][H - 1][W - 1][1], 0);
      EXPECT_EQ(wacc[t][H - 1][W - 1][1], 255);
      for (int y = 0; y < H; ++y)
        for (int x = 0; x < W; ++x)
          for (int c = 0; c < 3; ++c) {
            ASSERT_EQ(acc[t][y][x][c], stored_agentview(t, d, H - 1 - y, W - 1 - x, c)) << t << y << x << c;
            ASSERT_EQ(wacc[t][y][x][c], stored_wrist(t, d, H - 1 - y, W - 1 - x, c));
          }
    }
  }
}

TEST_F(LiberoTest, RotationCanBeTurnedOffAndKeysRenamed) {
  LiberoOptions options;
  options.rotate_180 = false;
  options.wrist_key = "observation.images.wrist_image";
  const LiberoSource source(kLiberoFixture, options);
  const Episode e = source.read_episode(0);
  EXPECT_EQ(e.cameras.at("observation.images.image")[0][0][0][0].item<uint8_t>(), 255);
  EXPECT_EQ(e.cameras.at("observation.images.wrist_image")[0][0][0][1].item<uint8_t>(), 255);
}

TEST_F(LiberoTest, TruncatedFileIsAnErrorNamingIt) {
  const std::string bytes = testing::read_bytes(kLiberoFixture);
  const fs::path cut = dir_ / "cut_demo.hdf5";
  testing::write_bytes(cut, std::string_view(bytes).substr(0, bytes.size() / 2));
  expect_error([&] { LiberoSource{cut}; }, {cut.string()});
  expect_error([&] { LiberoSource{dir_ / "missing.hdf5"}; }, {"missing.hdf5", "no such file"});
  fs::create_directories(dir_ / "empty");
  expect_error([&] { LiberoSource{dir_ / "empty"}; }, {"empty", "no .hdf5 files"});
}

#if FIBERTUNE_TEST_HAVE_HDF5

// What to leave out or break in a test-built LIBERO file.
struct Spec {
  std::vector<int> demos = {0};
  int frames = 3;
  int image_frames = -1;  // agentview frames (-1: = frames)
  bool wrist = true;
  bool split_pose = false;  // ee_pos + ee_ori instead of ee_states
  bool float_images = false;
  std::string problem_info = R"({"language_instruction": "stack the bowls"})";  // empty: none
};

// Demo n's action[t][j] = n + 0.01 t + 0.001 j, state[t][j] = -n - 0.01 t - 0.001 j.
fs::path write_libero(const fs::path& path, const Spec& s) {
  testing::H5TestWriter w(path);
  w.group("data");
  if (!s.problem_info.empty()) w.string_attribute("data", "problem_info", s.problem_info);
  const int T = s.frames;
  for (int n : s.demos) {
    const std::string g = "data/demo_" + std::to_string(n);
    std::vector<double> action, state;
    for (int t = 0; t < T; ++t) {
      for (int j = 0; j < 7; ++j) action.push_back(n + 0.01 * t + 0.001 * j);
      for (int j = 0; j < 8; ++j) state.push_back(-n - 0.01 * t - 0.001 * j);
    }
    w.dataset(g + "/actions", {hsize_t(T), 7}, action);
    std::vector<double> pose, pos, ori, grip;
    for (int t = 0; t < T; ++t)
      for (int j = 0; j < 8; ++j) {
        const double v = state[t * 8 + j];
        (j < 6 ? pose : grip).push_back(v);
        if (j < 3)
          pos.push_back(v);
        else if (j < 6)
          ori.push_back(v);
      }
    if (s.split_pose) {
      w.dataset(g + "/obs/ee_pos", {hsize_t(T), 3}, pos);
      w.dataset(g + "/obs/ee_ori", {hsize_t(T), 3}, ori);
    } else {
      w.dataset(g + "/obs/ee_states", {hsize_t(T), 6}, pose);
    }
    w.dataset(g + "/obs/gripper_states", {hsize_t(T), 2}, grip);
    const int TI = s.image_frames < 0 ? T : s.image_frames;
    const std::vector<hsize_t> shape = {hsize_t(TI), 4, 6, 3};
    if (s.float_images) {
      w.dataset(g + "/obs/agentview_rgb", shape, std::vector<float>(TI * 72, 0.5f));
    } else {
      w.dataset(g + "/obs/agentview_rgb", shape, std::vector<uint8_t>(TI * 72, 7));
    }
    if (s.wrist) w.dataset(g + "/obs/eye_in_hand_rgb", {hsize_t(T), 4, 6, 3}, std::vector<uint8_t>(T * 72, 9));
  }
  return path;
}

TEST_F(LiberoTest, DemosComeInNumericOrderAndFoldersInNameOrder) {
  fs::create_directories(dir_ / "suite");
  write_libero(dir_ / "suite" / "b_demo.hdf5", {.demos = {10, 2, 0}});
  write_libero(dir_ / "suite" / "KITCHEN_SCENE1_a_task_demo.hdf5",
               {.demos = {1}, .split_pose = true, .problem_info = ""});
  fs::create_directories(dir_ / "suite" / "not_a_file.hdf5");  // folders are skipped
  testing::write_bytes(dir_ / "suite" / "notes.txt", "ignored");
  const LiberoSource source(dir_ / "suite");
  ASSERT_EQ(source.num_episodes(), 4);
  EXPECT_EQ(source.file_tasks(), (std::vector<std::string>{"a task", "stack the bowls"}));
  const std::vector<int> order = {1, 0, 2, 10};
  for (int i = 0; i < 4; ++i) {
    const Episode e = source.read_episode(i);
    const int n = order[i];
    EXPECT_EQ(e.task, i == 0 ? "a task" : "stack the bowls");
    EXPECT_EQ(e.features.at("action")[2][3].item<float>(), static_cast<float>(n + 0.02 + 0.003)) << i;
    // ee_pos + ee_ori (file a) and ee_states (file b) give the same 8-D state.
    EXPECT_EQ(e.features.at("observation.state")[1][4].item<float>(), static_cast<float>(-n - 0.01 - 0.004)) << i;
    EXPECT_EQ(e.features.at("observation.state")[1][7].item<float>(), static_cast<float>(-n - 0.01 - 0.007)) << i;
  }
  EXPECT_NE(source.describe(3).find("b_demo.hdf5: data/demo_10"), std::string::npos) << source.describe(3);
}

TEST_F(LiberoTest, ProblemInfoAsAListOfWordsOrCharacters) {
  write_libero(dir_ / "w.hdf5", {.problem_info = R"({"language_instruction": ["open", "the", "drawer"]})"});
  EXPECT_EQ(LiberoSource(dir_ / "w.hdf5").file_tasks()[0], "open the drawer");
  write_libero(dir_ / "c.hdf5", {.problem_info = R"({"language_instruction": ["o", "p", "e", "n", " ", "i", "t"]})"});
  EXPECT_EQ(LiberoSource(dir_ / "c.hdf5").file_tasks()[0], "open it");
}

TEST_F(LiberoTest, BadFilesNameTheFileAndObject) {
  const auto p = [&](const char* name) { return (dir_ / name).string(); };
  write_libero(dir_ / "no_wrist.hdf5", {.wrist = false});
  expect_error([&] { LiberoSource{dir_ / "no_wrist.hdf5"}; },
               {p("no_wrist.hdf5"), "data/demo_0/obs/eye_in_hand_rgb", "missing"});
  write_libero(dir_ / "lengths.hdf5", {.frames = 5, .image_frames = 4});
  expect_error([&] { LiberoSource{dir_ / "lengths.hdf5"}; },
               {p("lengths.hdf5"), "data/demo_0/obs/agentview_rgb", "shape [4, 4, 6, 3], expected [5, *, *, 3]"});
  write_libero(dir_ / "floats.hdf5", {.float_images = true});
  expect_error([&] { LiberoSource{dir_ / "floats.hdf5"}; }, {"agentview_rgb", "float32, expected uint8"});
  write_libero(dir_ / "json.hdf5", {.problem_info = "{not json"});
  expect_error([&] { LiberoSource{dir_ / "json.hdf5"}; },
               {p("json.hdf5"), "attribute 'problem_info'", "not valid JSON"});
  write_libero(dir_ / "none.hdf5", {.demos = {}});
  expect_error([&] { LiberoSource{dir_ / "none.hdf5"}; }, {p("none.hdf5"), "no demo_<n> groups"});
  {
    testing::H5TestWriter w(dir_ / "empty.hdf5");
    w.group("other");
  }
  expect_error([&] { LiberoSource{dir_ / "empty.hdf5"}; }, {p("empty.hdf5"), "data: missing"});
}

#endif  // FIBERTUNE_TEST_HAVE_HDF5

// ---------------------------------------------------------------------------------------
// CALVIN

class CalvinTest : public TempDirTest {
 protected:
  // Copies the NumPy-written fixture folder (optionally without its language annotations).
  fs::path copy_fixture(bool language = true) {
    const fs::path out = dir_ / "calvin";
    fs::copy(kFixtures / "calvin", out, fs::copy_options::recursive);
    if (!language) fs::remove_all(out / "lang_annotations");
    return out;
  }
};

TEST_F(CalvinTest, LanguageWindowsBecomeEpisodes) {
  const CalvinSource source(kFixtures / "calvin");
  EXPECT_TRUE(source.annotated());
  ASSERT_EQ(source.num_episodes(), 2);
  EXPECT_EQ(source.windows()[0].start, 100);
  EXPECT_EQ(source.windows()[0].end, 102);
  EXPECT_EQ(source.windows()[1].start, 103);
  EXPECT_EQ(source.windows()[1].end, 107);
  const auto& f = source.features();
  ASSERT_EQ(f.size(), 5u);
  EXPECT_EQ(f[0].key, "observation.images.static");
  EXPECT_EQ(f[0].shape, (std::vector<int64_t>{20, 24, 3}));
  EXPECT_EQ(f[1].key, "observation.images.gripper");
  EXPECT_EQ(f[1].shape, (std::vector<int64_t>{12, 10, 3}));
  EXPECT_EQ(f[2].shape, (std::vector<int64_t>{15}));
  EXPECT_EQ(f[3].key, "observation.environment_state");
  EXPECT_EQ(f[3].shape, (std::vector<int64_t>{24}));
  EXPECT_EQ(f[4].key, "action");

  const Episode e = source.read_episode(1);
  EXPECT_EQ(e.task, "push the blue block to the left");
  ASSERT_EQ(e.length(), 5);
  for (int t = 0; t < 5; ++t) {
    const int i = 103 + t;
    for (int j = 0; j < 15; ++j)
      EXPECT_EQ(e.features.at("observation.state")[t][j].item<float>(), static_cast<float>(i + 0.01 * j));
    for (int j = 0; j < 24; ++j)
      EXPECT_EQ(e.features.at("observation.environment_state")[t][j].item<float>(), static_cast<float>(-i - 0.01 * j));
    for (int j = 0; j < 7; ++j)
      EXPECT_EQ(e.features.at("action")[t][j].item<float>(), static_cast<float>(0.1 * (j - 3) + 0.001 * i));
    // CALVIN stores images upright: nothing is flipped.
    auto s = e.cameras.at("observation.images.static").accessor<uint8_t, 4>();
    auto g = e.cameras.at("observation.images.gripper").accessor<uint8_t, 4>();
    EXPECT_EQ(s[t][0][0][0], 255);
    EXPECT_EQ(s[t][0][0][1], 255);
    EXPECT_EQ(s[t][0][0][2], 0);
    EXPECT_EQ(s[t][19][23][1], (3 * i + 5 * 19 + 2 * 23 + 70) % 256);
    EXPECT_EQ(g[t][11][9][2], (7 * i + 3 * 11 + 11 * 9 + 100) % 256);
  }
  EXPECT_EQ(source.read_episode(0).task, "open the drawer");
}

TEST_F(CalvinTest, WithoutAnnotationsTheRecordedSegmentsAreEpisodes) {
  CalvinOptions options;
  options.action_source = "actions";
  options.environment_key = "";
  const CalvinSource source(copy_fixture(false), options);
  EXPECT_FALSE(source.annotated());
  ASSERT_EQ(source.num_episodes(), 2);
  EXPECT_EQ(source.windows()[1].start, 104);
  EXPECT_EQ(source.windows()[1].end, 107);
  EXPECT_EQ(source.features().size(), 4u);  // no environment state
  const Episode e = source.read_episode(0);
  EXPECT_EQ(e.task, "play");
  ASSERT_EQ(e.length(), 4);
  EXPECT_EQ(e.features.at("action")[3][6].item<float>(), static_cast<float>(0.5 * 103 + 0.006));
  // use_language = false ignores annotations that exist.
  CalvinOptions segments;
  segments.use_language = false;
  EXPECT_FALSE(CalvinSource(kFixtures / "calvin", segments).annotated());
}

// A CALVIN frame built here, as calvin_env writes it (np.savez_compressed).
// Images: a smooth gradient (60 + y + x + 30 c + 2 (i - 100)) with an 8x8 block of
// (255, 0, 0) top-left in rgb_static when it is at least 16 wide.
void write_frame(const fs::path& path, int i, bool robot_obs = true, int static_size = 20, int static_width = 24,
                 int gripper_size = 12, int gripper_width = 10) {
  using numpy::Array;
  using numpy::DType;
  Array actions(DType::kFloat64, {7}), rel(DType::kFloat64, {7}), robot(DType::kFloat64, {15});
  Array rgb_static(DType::kUInt8, {static_size, static_width, 3}),
      rgb_gripper(DType::kUInt8, {gripper_size, gripper_width, 3});
  for (Array* image : {&rgb_static, &rgb_gripper}) {
    const int64_t h = image->shape()[0], w = image->shape()[1];
    auto px = image->mutable_values<uint8_t>();
    for (int64_t y = 0; y < h; ++y)
      for (int64_t x = 0; x < w; ++x)
        for (int c = 0; c < 3; ++c) {
          const bool marker = image == &rgb_static && w >= 16 && y < 8 && x < 8;
          px[(y * w + x) * 3 + c] =
              static_cast<uint8_t>(marker ? (c == 0 ? 255 : 0) : 60 + y + x + 30 * c + 2 * (i - 100));
        }
  }
  for (int j = 0; j < 7; ++j) {
    actions.mutable_values<double>()[j] = 0.5 * i;
    rel.mutable_values<double>()[j] = 0.001 * i;
  }
  for (int j = 0; j < 15; ++j) robot.mutable_values<double>()[j] = i;
  std::vector<testing::NpzMember> entries = {
      {"actions", actions}, {"rel_actions", rel}, {"rgb_static", rgb_static}, {"rgb_gripper", rgb_gripper}};
  if (robot_obs) entries.push_back({"robot_obs", robot});
  testing::write_npz(path, entries, testing::ZipMethod::kDeflated);
}

TEST_F(CalvinTest, BuiltFramesWithAnnotationsRead) {
  const fs::path d = dir_ / "built";
  fs::create_directories(d / "lang_annotations");
  for (int i = 100; i <= 107; ++i) write_frame(d / ("episode_0000" + std::to_string(i) + ".npz"), i);
  fs::copy_file(kFixtures / "calvin" / "lang_annotations" / "auto_lang_ann.npy",
                d / "lang_annotations" / "auto_lang_ann.npy");
  const CalvinSource source(d);
  EXPECT_EQ(source.features().size(), 4u);  // these frames have no scene_obs
  const Episode e = source.read_episode(0);
  EXPECT_EQ(e.features.at("action")[2][0].item<float>(), static_cast<float>(0.001 * 102));
  EXPECT_EQ(e.features.at("observation.state")[1][14].item<float>(), 101.0f);
}

TEST_F(CalvinTest, BadFoldersNameTheFileAndKey) {
  {
    const fs::path d = copy_fixture();
    fs::remove(d / "episode_0000105.npz");
    expect_error([&] { CalvinSource{d}; }, {"episode_0000105.npz", "missing", "spans frames [103, 107]"});
    fs::remove_all(d);
  }
  {
    const fs::path d = copy_fixture();
    write_frame(d / "episode_0000104.npz", 104, /*robot_obs=*/false);
    const CalvinSource source(d);
    expect_error([&] { source.read_episode(1); }, {"episode_0000104.npz", "robot_obs"});
    write_frame(d / "episode_0000104.npz", 104, true, /*static_size=*/22);
    expect_error([&] { source.read_episode(1); },
                 {"episode_0000104.npz", "'rgb_static'", "(22, 24, 3)", "first frame's is (20, 24, 3)"});
    fs::copy_file(kFixtures / "calvin" / "episode_0000104.npz", d / "episode_0000104.npz",
                  fs::copy_options::overwrite_existing);
    EXPECT_NO_THROW(source.read_episode(1));
    const std::string bytes = testing::read_bytes(d / "episode_0000106.npz");
    testing::write_bytes(d / "episode_0000106.npz", std::string_view(bytes).substr(0, bytes.size() / 2));
    expect_error([&] { source.read_episode(1); }, {"episode_0000106.npz"});
    fs::remove_all(d);
  }
  {
    const fs::path d = copy_fixture();
    const fs::path ann = d / "lang_annotations" / "auto_lang_ann.npy";
    const std::string bytes = testing::read_bytes(ann);
    testing::write_bytes(ann, std::string_view(bytes).substr(0, bytes.size() - 20));
    expect_error([&] { CalvinSource{d}; }, {ann.string()});
    fs::remove_all(d / "lang_annotations");
    fs::remove(d / "ep_start_end_ids.npy");
    expect_error([&] { CalvinSource{d}; }, {d.string(), "neither", "ep_start_end_ids.npy"});
    fs::remove_all(d);
  }
  fs::create_directories(dir_ / "nothing");
  expect_error([&] { CalvinSource{dir_ / "nothing"}; }, {"nothing", "no episode_XXXXXXX.npz frames"});
  CalvinOptions bad;
  bad.action_source = "velocities";
  expect_error([&] { CalvinSource(kFixtures / "calvin", bad); }, {"rel_actions or actions", "velocities"});
}

// ---------------------------------------------------------------------------------------
// Conversion to LeRobot v3.0, read back with LeRobotDataset and checked by verify.

#if FIBERTUNE_TEST_HAVE_VIDEO

// Mean absolute difference of two uint8 image stacks.
double mean_abs_diff(const torch::Tensor& a, const torch::Tensor& b) {
  return (a.to(torch::kFloat) - b.to(torch::kFloat)).abs().mean().item<double>();
}

bool is_red(const torch::Tensor& pixel) {
  return pixel[0].item<int>() > 180 && pixel[1].item<int>() < 80 && pixel[2].item<int>() < 80;
}

// Converts, verifies, reopens, and checks every episode against the source: numbers
// identical, images within codec loss. Returns the reopened dataset.
std::unique_ptr<LeRobotDataset> convert_and_compare(const EpisodeSource& source, const fs::path& out,
                                                    double max_image_error, ConvertOptions options = {}) {
  int64_t calls = 0;
  const ConvertReport report =
      convert_to_lerobot(source, out, options, [&](int64_t done, int64_t total, int64_t, const std::string&) {
        ++calls;
        EXPECT_EQ(done, calls);
        EXPECT_LE(done, total);
      });
  const VerifyReport verify = verify_lerobot_dataset(out);
  for (const auto& p : verify.problems) ADD_FAILURE() << p;
  auto ds = LeRobotDataset::open(out);
  const int64_t n = options.max_episodes < 0 ? source.num_episodes() : options.max_episodes;
  EXPECT_EQ(ds->num_episodes(), n);
  EXPECT_EQ(report.episodes, n);
  EXPECT_EQ(ds->info().version, LeRobotVersion::kV30);
  EXPECT_EQ(ds->info().fps, options.fps.value_or(source.fps()));
  for (int64_t i = 0; i < n; ++i) {
    const Episode want = source.read_episode(i);
    const Episode got = ds->read_episode(ds->episodes()[static_cast<size_t>(i)].episode_index);
    EXPECT_EQ(got.task, want.task) << i;
    for (const auto& [key, t] : want.features) {
      if (!got.features.count(key)) {
        ADD_FAILURE() << "no feature " << key;
        continue;
      }
      EXPECT_TRUE(torch::equal(got.features.at(key).reshape(t.sizes()), t)) << key << " episode " << i;
    }
    for (const auto& [key, t] : want.cameras) {
      if (!got.cameras.count(key) || got.cameras.at(key).sizes() != t.sizes()) {
        ADD_FAILURE() << "camera " << key << " missing or of another shape";
        continue;
      }
      EXPECT_LT(mean_abs_diff(got.cameras.at(key), t), max_image_error) << key << " episode " << i;
    }
  }
  return ds;
}

#if FIBERTUNE_TEST_HAVE_HDF5

TEST_F(LiberoTest, ConvertsToLeRobotUprightAndReadsBack) {
  // 64x64 so that SVT-AV1 (LeRobot's encoder) takes it. Stored upside down: an 8x8 red block
  // top-left must come out bottom-right.
  const fs::path file = dir_ / "put_the_bowl_on_the_plate_demo.hdf5";
  {
    testing::H5TestWriter w(file);
    w.group("data");
    for (int n = 0; n < 2; ++n) {
      const int T = 4 + n;
      const std::string g = "data/demo_" + std::to_string(n);
      std::vector<double> action, pose, grip;
      for (int t = 0; t < T; ++t) {
        for (int j = 0; j < 7; ++j) action.push_back(std::sin(n + 0.3 * t + j));
        for (int j = 0; j < 6; ++j) pose.push_back(std::cos(n + 0.2 * t + j));
        for (int j = 0; j < 2; ++j) grip.push_back(0.04 - 0.001 * t - 0.01 * j);
      }
      w.dataset(g + "/actions", {hsize_t(T), 7}, action);
      w.dataset(g + "/obs/ee_states", {hsize_t(T), 6}, pose);
      w.dataset(g + "/obs/gripper_states", {hsize_t(T), 2}, grip);
      for (const char* cam : {"agentview_rgb", "eye_in_hand_rgb"}) {
        std::vector<uint8_t> px(T * 64 * 64 * 3);
        for (int t = 0; t < T; ++t)
          for (int y = 0; y < 64; ++y)
            for (int x = 0; x < 64; ++x)
              for (int c = 0; c < 3; ++c)
                px[((t * 64 + y) * 64 + x) * 3 + c] =
                    (y < 8 && x < 8) ? (c == 0 ? 255 : 0) : static_cast<uint8_t>(60 + y + x + 30 * c + 2 * t);
        w.dataset(g + "/obs/" + cam, {hsize_t(T), 64, 64, 3}, px);
      }
    }
  }
  const LiberoSource source(file);
  const auto ds = convert_and_compare(source, dir_ / "out", 4.0);
  EXPECT_EQ(ds->tasks(), (std::vector<std::string>{"put the bowl on the plate"}));
  EXPECT_EQ(ds->info().robot_type, "panda");
  const Episode e = ds->read_episode(0);
  for (const char* key : {"observation.images.image", "observation.images.image2"}) {
    const auto image = e.cameras.at(key);
    for (int t = 0; t < 4; ++t) {
      EXPECT_TRUE(is_red(image[t][60][60])) << key << " " << image[t][60][60];
      EXPECT_FALSE(is_red(image[t][3][3])) << key;
    }
  }
}

#endif  // FIBERTUNE_TEST_HAVE_HDF5

TEST_F(CalvinTest, ConvertsToLeRobotAndReadsBack) {
  // Realistic camera sizes but multiples of 16 wide; 32x32 is under SVT-AV1's minimum, so
  // the conversion falls back to H.264 for the dataset.
  const fs::path d = dir_ / "built";
  fs::create_directories(d / "lang_annotations");
  for (int i = 100; i <= 107; ++i)
    write_frame(d / ("episode_0000" + std::to_string(i) + ".npz"), i, true, 64, 64, 32, 32);
  fs::copy_file(kFixtures / "calvin" / "lang_annotations" / "auto_lang_ann.npy",
                d / "lang_annotations" / "auto_lang_ann.npy");
  const CalvinSource source(d);
  ConvertOptions options;
  options.fps = 15;
  const auto ds = convert_and_compare(source, dir_ / "out", 4.0, options);
  EXPECT_EQ(ds->tasks(), (std::vector<std::string>{"open the drawer", "push the blue block to the left"}));
  const auto* gripper = ds->info().find("observation.images.gripper");
  ASSERT_NE(gripper, nullptr);
  EXPECT_EQ(gripper->shape, (std::vector<int64_t>{32, 32, 3}));
  const Episode e = ds->read_episode(1);
  EXPECT_TRUE(is_red(e.cameras.at("observation.images.static")[2][3][3]));  // upright as stored
  EXPECT_FALSE(is_red(e.cameras.at("observation.images.static")[2][60][60]));
}

TEST_F(CalvinTest, MaxEpisodesAndAFailedConversionLeavesNothing) {
  const fs::path d = dir_ / "built";
  fs::create_directories(d);
  for (int i = 100; i <= 107; ++i)
    write_frame(d / ("episode_0000" + std::to_string(i) + ".npz"), i, i != 105, 64, 64, 32, 32);
  fs::copy_file(kFixtures / "calvin" / "ep_start_end_ids.npy", d / "ep_start_end_ids.npy");
  const CalvinSource source(d);
  ConvertOptions first;
  first.max_episodes = 1;
  const auto ds = convert_and_compare(source, dir_ / "first", 4.0, first);
  EXPECT_EQ(ds->tasks(), (std::vector<std::string>{"play"}));
  // Episode 1 spans frame 105, which has no robot_obs: one error naming it, and no dataset.
  expect_error([&] { convert_to_lerobot(source, dir_ / "all", {}); }, {"episode_0000105.npz", "robot_obs"});
  EXPECT_FALSE(fs::exists(dir_ / "all"));
  EXPECT_FALSE(fs::exists(dir_ / "all.partial"));
  expect_error([&] { convert_to_lerobot(source, dir_ / "first", first); }, {"first", "already exists"});
}

TEST(LeRobotV21Source, ConvertsToV30WithTheSameNumbersAndTasks) {
  const fs::path v21 = fs::path(FIBERTUNE_TEST_DATA_DIR) / "lerobot" / "v21";
  const LeRobotV21Source source(v21);
  EXPECT_EQ(source.dataset().info().version, LeRobotVersion::kV21);
  for (const auto& f : source.features()) EXPECT_NE(f.key, "timestamp");
  const fs::path out = fs::temp_directory_path() / ("fibertune_v21_to_v30_" + std::to_string(::getpid()));
  fs::remove_all(out);
  // Compared with the v2.1 frames as decoded: the re-encoding's own loss only.
  const auto ds = convert_and_compare(source, out, 4.0);
  EXPECT_EQ(ds->tasks(), source.dataset().tasks());
  EXPECT_EQ(ds->info().robot_type, source.dataset().info().robot_type);
  fs::remove_all(out);
}

#endif  // FIBERTUNE_TEST_HAVE_VIDEO

}  // namespace
}  // namespace fibertune
