#include "nn/tensor_file.h"

#include <gtest/gtest.h>
#include <torch/torch.h>
#include <unistd.h>

#include <fstream>

#include "core/error.h"

namespace fibertune {
namespace {

using safetensors::DType;

class TensorFileTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = std::filesystem::temp_directory_path() / ("fibertune_" + std::string(info->test_suite_name()) + "_" +
                                                     info->name() + "_" + std::to_string(::getpid()));
    std::filesystem::remove_all(dir_);
    std::filesystem::create_directories(dir_);
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }

  std::filesystem::path dir_;
};

const torch::ScalarType kAllTypes[] = {torch::kDouble, torch::kFloat, torch::kHalf, torch::kBFloat16, torch::kLong,
                                       torch::kInt,    torch::kShort, torch::kChar, torch::kByte,     torch::kBool};

// Values that fit every dtype exactly (small integers), varied per position.
torch::Tensor sample(torch::ScalarType type, torch::IntArrayRef shape) {
  auto values = torch::arange(c10::multiply_integers(shape), torch::kDouble).remainder(7) - 2;
  if (type == torch::kByte) values = values.abs();
  return values.reshape(shape).to(type);
}

TEST(DTypeMappingTest, RoundTripsEverySupportedType) {
  for (auto type : kAllTypes) EXPECT_EQ(to_scalar_type(to_dtype(type, "ctx")), type);
  EXPECT_EQ(to_dtype(torch::kBFloat16, "ctx"), DType::kBF16);
  EXPECT_EQ(to_dtype(torch::kChar, "ctx"), DType::kI8);
}

TEST(DTypeMappingTest, UnsupportedTypeNamesContext) {
  try {
    to_dtype(torch::kComplexFloat, "f.safetensors: tensor 'z'");
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()).rfind("f.safetensors: tensor 'z': dtype ComplexFloat", 0), 0u) << e.what();
  }
}

TEST_F(TensorFileTest, RoundTripsEveryDTypeAndShape) {
  std::vector<std::pair<std::string, torch::Tensor>> tensors;
  for (auto type : kAllTypes) {
    const std::string name = c10::toString(type);
    tensors.emplace_back(name + ".matrix", sample(type, {3, 4}));
    tensors.emplace_back(name + ".scalar", sample(type, {}));
    tensors.emplace_back(name + ".empty", torch::empty({0, 5}, type));
  }
  save_tensors(dir_ / "all.safetensors", tensors, {{"eta", "0.0001"}});

  const auto loaded = load_tensors(dir_ / "all.safetensors");
  ASSERT_EQ(loaded.size(), tensors.size());
  for (const auto& [name, tensor] : tensors) {
    const auto& back = loaded.at(name);
    EXPECT_EQ(back.scalar_type(), tensor.scalar_type()) << name;
    EXPECT_EQ(back.sizes(), tensor.sizes()) << name;
    EXPECT_TRUE(torch::equal(back, tensor)) << name;
  }
  EXPECT_EQ(safetensors::File::open(dir_ / "all.safetensors").metadata().at("eta"), "0.0001");
}

TEST_F(TensorFileTest, SavesViewsAndTensorsThatNeedGradients) {
  const auto base = torch::randn({4, 6}, torch::kDouble);
  const std::vector<std::pair<std::string, torch::Tensor>> tensors = {
      {"transposed", base.t()},
      {"strided", base.index({torch::indexing::Slice(1, 4, 2), torch::indexing::Slice(0, 6, 3)})},
      {"grad", torch::randn({3}, torch::requires_grad())},
      {"negated", torch::_neg_view(base)},
  };
  save_tensors(dir_ / "views.safetensors", tensors);
  const auto loaded = load_tensors(dir_ / "views.safetensors");
  for (const auto& [name, tensor] : tensors) {
    EXPECT_TRUE(torch::equal(loaded.at(name), tensor.detach().resolve_neg())) << name;
  }
}

TEST_F(TensorFileTest, UnsupportedTensorsNameTheTensorAndWriteNothing) {
  const auto path = dir_ / "bad.safetensors";
  const auto expect_rejected = [&](const torch::Tensor& tensor, const std::string& part) {
    try {
      save_tensors(path, {{"ok", torch::ones({2})}, {"bad", tensor}});
      FAIL() << "expected an error";
    } catch (const Error& e) {
      EXPECT_EQ(std::string(e.what()).rfind(path.string() + ": tensor 'bad': " + part, 0), 0u) << e.what();
    }
    EXPECT_FALSE(std::filesystem::exists(path));
  };
  expect_rejected(torch::ones({2}, torch::kComplexDouble), "dtype ComplexDouble");
  expect_rejected(torch::Tensor(), "tensor is undefined");
  expect_rejected(torch::eye(3).to_sparse(), "only dense tensors");
}

TEST_F(TensorFileTest, ZeroCopyViewsShareTheMappingAndOutliveTheFile) {
  const auto values = torch::arange(12, torch::kFloat).reshape({3, 4});
  save_tensors(dir_ / "v.safetensors", {{"w", values}});
  torch::Tensor view;
  {
    const auto file = safetensors::File::open(dir_ / "v.safetensors");
    const auto& info = file.at("w");
    view = to_tensor(file, info, /*copy=*/false);
    EXPECT_EQ(view.data_ptr(), static_cast<const void*>(file.bytes(info).data()));
    const auto copy = to_tensor(file, info);
    EXPECT_NE(copy.data_ptr(), static_cast<const void*>(file.bytes(info).data()));
    EXPECT_TRUE(torch::equal(copy, values));
  }
  EXPECT_TRUE(torch::equal(view, values));  // the deleter keeps the mapping alive
}

TEST_F(TensorFileTest, MisalignedDataIsCopiedEvenWhenAViewWasAsked) {
  // After one U8 byte, the F32 tensor starts at data offset 1: not 4-byte aligned.
  const auto values = torch::tensor({1.5f, -2.0f, 3.25f});
  save_tensors(dir_ / "m.safetensors", {{"pad", torch::ones({1}, torch::kByte)}, {"w", values}});
  const auto file = safetensors::File::open(dir_ / "m.safetensors");
  const auto& info = file.at("w");
  ASSERT_EQ(info.begin, 1u);
  const auto tensor = to_tensor(file, info, /*copy=*/false);
  EXPECT_NE(tensor.data_ptr(), static_cast<const void*>(file.bytes(info).data()));
  EXPECT_TRUE(torch::equal(tensor, values));
}

TEST_F(TensorFileTest, BoolBytesOtherThanZeroAndOneReadAsTrue) {
  const uint8_t raw[] = {0, 1, 2, 255};
  safetensors::write(dir_ / "b.safetensors", {{"b", DType::kBool, {4}, std::as_bytes(std::span(raw))}});
  const auto file = safetensors::File::open(dir_ / "b.safetensors");
  EXPECT_TRUE(torch::equal(load_tensor(file, "b"), torch::tensor({false, true, true, true})));
}

TEST_F(TensorFileTest, LoadTensorNamesFileForMissingTensor) {
  save_tensors(dir_ / "a.safetensors", {{"a", torch::ones({1})}});
  const auto file = safetensors::File::open(dir_ / "a.safetensors");
  try {
    load_tensor(file, "nope");
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()), (dir_ / "a.safetensors").string() + ": no tensor named 'nope'");
  }
}

TEST_F(TensorFileTest, LoadsShardedCheckpoints) {
  save_tensors(dir_ / "s1.safetensors", {{"a", torch::ones({2})}, {"b", torch::zeros({3})}});
  save_tensors(dir_ / "s2.safetensors", {{"c", torch::full({2, 2}, 7.0)}});
  std::ofstream(dir_ / "model.safetensors.index.json")
      << R"({"weight_map": {"a": "s1.safetensors", "b": "s1.safetensors", "c": "s2.safetensors"}})";
  const auto loaded = load_tensors(dir_);
  ASSERT_EQ(loaded.size(), 3u);
  EXPECT_TRUE(torch::equal(loaded.at("b"), torch::zeros({3})));
  EXPECT_TRUE(torch::equal(loaded.at("c"), torch::full({2, 2}, 7.0)));
}

TEST(ReferenceFileTest, LoadsObjectiveSmall) {
  const auto tensors = load_tensors(FIBERTUNE_TEST_DATA_DIR "/objective/small.safetensors");
  const auto& tokens = tensors.at("in.tokens");
  EXPECT_EQ(tokens.scalar_type(), torch::kDouble);
  EXPECT_EQ(tokens.sizes(), (std::vector<int64_t>{2, 5, 12}));
  EXPECT_DOUBLE_EQ(tokens[0][0][0].item<double>(), -0.31128955419003207);
  EXPECT_DOUBLE_EQ(tokens[0][0][1].item<double>(), -0.7130302768401124);
}

}  // namespace
}  // namespace fibertune
