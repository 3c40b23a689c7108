// LeRobot `image` features (PNG in the data files): the writer stores them as Hugging Face
// datasets embed images, the reader decodes them losslessly, and verify checks them. None of
// it needs FFmpeg, so these tests run in every build.
#include <gtest/gtest.h>

#include <fstream>

#include <nlohmann/json.hpp>

#include "data/lerobot/dataset.h"
#include "data/lerobot/verify.h"
#include "data/lerobot/writer.h"
#include "io/parquet/reader.h"
#include "lerobot_test_support.h"
#include "support/test_support.h"

namespace fibertune::testing {
namespace {

namespace fs = std::filesystem;
using Json = nlohmann::json;

class LeRobotImageTest : public TempDirTest {
 protected:
  fs::path out() const { return dir_ / "ds"; }

  void write(const std::vector<int64_t>& lengths) {
    auto features = small_features();
    features.back().type = FeatureType::kImage;
    LeRobotWriter writer(out(), features);
    for (size_t k = 0; k < lengths.size(); ++k)
      writer.add_episode(synthetic_episode(static_cast<int64_t>(k), lengths[k], "pick up the red block"));
    writer.finish();
  }
};

TEST_F(LeRobotImageTest, FramesRoundTripExactly) {
  const std::vector<int64_t> lengths = {6, 4};
  write(lengths);
  const auto ds = LeRobotDataset::open(out());
  EXPECT_EQ(ds->camera_keys(), std::vector<std::string>{kCamera});
  int64_t from = 0;
  for (int64_t k = 0; k < 2; ++k) {
    const auto want =
        synthetic_episode(k, lengths[static_cast<size_t>(k)], "pick up the red block").cameras.at(kCamera);
    EXPECT_TRUE(torch::equal(ds->read_episode(k).cameras.at(kCamera), want)) << "episode " << k;
    for (int64_t i = 0; i < lengths[static_cast<size_t>(k)]; ++i)
      EXPECT_TRUE(torch::equal(ds->get(from + i, {}, {kCamera}).cameras.at(kCamera), want[i])) << k << "/" << i;
    from += lengths[static_cast<size_t>(k)];
  }
  EXPECT_FALSE(fs::exists(out() / "videos"));
}

TEST_F(LeRobotImageTest, StoresLeRobotsLayout) {
  write({5});
  const Json info = Json::parse(std::ifstream(out() / "meta" / "info.json"));
  EXPECT_EQ(info["features"][kCamera]["dtype"], "image");
  EXPECT_EQ(info["features"][kCamera]["shape"], Json::array({kHeight, kWidth, 3}));
  EXPECT_TRUE(info["video_path"].is_null() || info["video_path"] == "") << info["video_path"];
  const auto reader = parquet::Reader::open(out() / "data" / "chunk-000" / "file-000.parquet");
  ASSERT_TRUE(reader.has_column(kCamera + ".bytes"));
  ASSERT_TRUE(reader.has_column(kCamera + ".path"));
  const auto png = reader.read_column(kCamera + ".bytes").get<std::string>();
  ASSERT_EQ(png.size(), 5u);
  EXPECT_EQ(png[0].substr(1, 3), "PNG");
  EXPECT_TRUE(reader.read_column(kCamera + ".path").is_null(0));
  std::string hf;
  for (const auto& kv : reader.key_value_metadata())
    if (kv.key == "huggingface") hf = kv.value.value_or("");
  EXPECT_EQ(Json::parse(hf)["info"]["features"][kCamera]["_type"], "Image");
  const Json stats = Json::parse(std::ifstream(out() / "meta" / "stats.json"));
  EXPECT_EQ(stats[kCamera]["mean"].size(), 3u);
}

TEST_F(LeRobotImageTest, VerifyDecodesEveryImage) {
  write({3, 4});
  const auto report = verify_lerobot_dataset(out());
  EXPECT_TRUE(report.ok()) << (report.problems.empty() ? "" : report.problems.front());
  EXPECT_EQ(report.image_frames_decoded, 7);
  EXPECT_EQ(report.video_files, 0);
}

TEST_F(LeRobotImageTest, AnImageOfTheWrongSizeNamesFileCameraEpisodeAndFrame) {
  write({3});
  Json info = Json::parse(std::ifstream(out() / "meta" / "info.json"));
  info["features"][kCamera]["shape"] = Json::array({32, 32, 3});
  std::ofstream(out() / "meta" / "info.json") << info.dump();
  const auto ds = LeRobotDataset::open(out());
  expect_error([&] { ds->get(2, {}, {kCamera}); },
               {"data/chunk-000/file-000.parquet: camera 'observation.images.front', episode 0, frame 2",
                "the image is 64x64 but info.json declares 32x32"});
}

}  // namespace
}  // namespace fibertune::testing
