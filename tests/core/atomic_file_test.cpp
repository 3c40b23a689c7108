#include "core/atomic_file.h"

#include <gtest/gtest.h>

#include <fstream>
#include <sstream>

#include "core/error.h"

namespace fibertune {
namespace {

std::string read_all(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

class AtomicFileTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() /
           ("fibertune_atomic_" + std::to_string(::testing::UnitTest::GetInstance()->random_seed()) +
            "_" + ::testing::UnitTest::GetInstance()->current_test_info()->name());
    std::filesystem::create_directories(dir_);
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }
  std::filesystem::path dir_;
};

TEST_F(AtomicFileTest, WritesContent) {
  write_file_atomically(dir_ / "a.txt", "hello");
  EXPECT_EQ(read_all(dir_ / "a.txt"), "hello");
}

TEST_F(AtomicFileTest, FailedWriteKeepsPreviousContentAndLeavesNoTemporary) {
  write_file_atomically(dir_ / "a.txt", "old");
  EXPECT_THROW(write_file_atomically(dir_ / "a.txt",
                                     [](std::ostream& out) {
                                       out << "partial";
                                       fail("simulated failure");
                                     }),
               Error);
  EXPECT_EQ(read_all(dir_ / "a.txt"), "old");
  int entries = 0;
  for (const auto& e : std::filesystem::directory_iterator(dir_)) {
    (void)e;
    ++entries;
  }
  EXPECT_EQ(entries, 1);
}

TEST_F(AtomicFileTest, MissingDirectoryIsAClearError) {
  try {
    write_file_atomically(dir_ / "no" / "such" / "a.txt", "x");
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("a.txt"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace fibertune
