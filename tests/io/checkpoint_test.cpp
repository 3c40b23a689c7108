#include <gtest/gtest.h>

#include "core/error.h"
#include "io/safetensors.h"
#include "support/test_support.h"

namespace fibertune::safetensors {
namespace {

using fibertune::testing::TempDirTest;
using fibertune::testing::write_bytes;

class CheckpointTest : public TempDirTest {
 protected:
  // Two shards: shard 1 holds a and b, shard 2 holds c.
  void write_shards() {
    write(dir_ / "model-00001-of-00002.safetensors", {{"a", DType::kF32, {2}, std::as_bytes(std::span(a_))},
                                                      {"b", DType::kF32, {1}, std::as_bytes(std::span(b_))}});
    write(dir_ / "model-00002-of-00002.safetensors", {{"c", DType::kF32, {2}, std::as_bytes(std::span(c_))}});
  }
  void write_index(const std::string& weight_map) {
    write_bytes(dir_ / "model.safetensors.index.json",
                "{\"metadata\": {\"total_size\": 20, \"format\": \"pt\"}, \"weight_map\": {" + weight_map + "}}");
  }
  static std::string kValidMap() {
    return R"("a": "model-00001-of-00002.safetensors", "b": "model-00001-of-00002.safetensors",
              "c": "model-00002-of-00002.safetensors")";
  }
  void expect_open_error(const std::filesystem::path& path, const std::vector<std::string>& parts) {
    try {
      Checkpoint::open(path);
      FAIL() << "expected an error";
    } catch (const Error& e) {
      const std::string message = e.what();
      EXPECT_EQ(message.rfind(path.string() + ": ", 0), 0u) << message;
      for (const auto& part : parts) EXPECT_NE(message.find(part), std::string::npos) << message;
    }
  }

  float a_[2] = {1, 2};
  float b_[1] = {3};
  float c_[2] = {4, 5};
};

float first_float(const TensorRef& ref) {
  float value = 0;
  std::memcpy(&value, ref.file->bytes(*ref.info).data(), sizeof value);
  return value;
}

TEST_F(CheckpointTest, OpensShardsThroughTheIndex) {
  write_shards();
  write_index(kValidMap());
  for (const auto& path : {dir_ / "model.safetensors.index.json", dir_}) {
    const Checkpoint checkpoint = Checkpoint::open(path);
    EXPECT_EQ(checkpoint.names(), (std::vector<std::string>{"a", "b", "c"}));
    EXPECT_EQ(checkpoint.files().size(), 2u);
    EXPECT_EQ(checkpoint.metadata().at("total_size"), "20");
    EXPECT_EQ(checkpoint.metadata().at("format"), "pt");
    EXPECT_EQ(first_float(checkpoint.at("b")), 3.0f);
    const TensorRef c = checkpoint.at("c");
    EXPECT_EQ(c.file->path().filename(), "model-00002-of-00002.safetensors");
    EXPECT_EQ(first_float(c), 4.0f);
    EXPECT_FALSE(checkpoint.find("d"));
  }
}

TEST_F(CheckpointTest, OpensASingleFileAndADirectoryHoldingOne) {
  float x[3] = {7, 8, 9};
  write(dir_ / "model.safetensors", {{"x", DType::kF32, {3}, std::as_bytes(std::span(x))}}, {{"eta", "0.1"}});
  for (const auto& path : {dir_ / "model.safetensors", dir_}) {
    const Checkpoint checkpoint = Checkpoint::open(path);
    EXPECT_EQ(checkpoint.names(), std::vector<std::string>{"x"});
    EXPECT_EQ(checkpoint.metadata().at("eta"), "0.1");
    EXPECT_EQ(first_float(checkpoint.at("x")), 7.0f);
  }
}

TEST_F(CheckpointTest, AtNamesTheCheckpoint) {
  write_shards();
  write_index(kValidMap());
  const Checkpoint checkpoint = Checkpoint::open(dir_);
  try {
    checkpoint.at("zz");
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()), (dir_ / "model.safetensors.index.json").string() + ": no tensor named 'zz'");
  }
}

TEST_F(CheckpointTest, MissingShardNamesIndexShardAndTensor) {
  write_shards();
  write_index(kValidMap() + R"(, "d": "model-00003-of-00003.safetensors")");
  expect_open_error(dir_ / "model.safetensors.index.json",
                    {"shard 'model-00003-of-00003.safetensors'", "tensor 'd'", "not found"});
}

TEST_F(CheckpointTest, TensorAbsentFromItsShard) {
  write_shards();
  write_index(R"("a": "model-00001-of-00002.safetensors", "c": "model-00001-of-00002.safetensors")");
  expect_open_error(dir_ / "model.safetensors.index.json",
                    {"tensor 'c' is mapped to shard 'model-00001-of-00002.safetensors'", "no such tensor"});
}

TEST_F(CheckpointTest, MalformedIndexes) {
  write_shards();
  const auto index = dir_ / "model.safetensors.index.json";
  write_bytes(index, "{\"metadata\": {}}");
  expect_open_error(index, {"\"weight_map\""});
  write_index(R"("a": 1)");
  expect_open_error(index, {"weight_map entry of tensor 'a' must be a shard file name"});
  write_index(R"("a": "model-00001-of-00002.safetensors", "a": "model-00001-of-00002.safetensors")");
  expect_open_error(index, {"duplicate key 'a'"});
  write_index(R"("a": "/etc/model.safetensors")");
  expect_open_error(index, {"shard '/etc/model.safetensors'", "is absolute"});
  write_index(R"("a": "../model-00001-of-00002.safetensors")");
  expect_open_error(index, {"climbs out with '..'"});
  write_bytes(index, "{\"weight_map\": ");
  expect_open_error(index, {"index: not valid JSON"});
  write_bytes(index, "[]");
  expect_open_error(index, {"index is a JSON array, not an object"});
}

TEST_F(CheckpointTest, ShardErrorsNameTheShard) {
  write_bytes(dir_ / "broken.safetensors", "xy");
  write_index(R"("a": "broken.safetensors")");
  try {
    Checkpoint::open(dir_);
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()).rfind((dir_ / "broken.safetensors").string() + ": ", 0), 0u) << e.what();
  }
}

TEST_F(CheckpointTest, EmptyDirectoryIsAnError) {
  expect_open_error(dir_, {"neither model.safetensors nor model.safetensors.index.json"});
}

}  // namespace
}  // namespace fibertune::safetensors
