#include "core/atomic_file.h"

#include <gtest/gtest.h>

#include <fstream>
#include <sstream>

#include "core/error.h"
#include "support/test_support.h"

namespace fibertune {
namespace {

using testing::read_bytes;

class AtomicFileTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() /
           ("fibertune_atomic_" + std::to_string(::testing::UnitTest::GetInstance()->random_seed()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    std::filesystem::create_directories(dir_);
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }
  std::filesystem::path dir_;
};

TEST_F(AtomicFileTest, WritesContent) {
  write_file_atomically(dir_ / "a.txt", "hello");
  EXPECT_EQ(read_bytes(dir_ / "a.txt"), "hello");
}

TEST_F(AtomicFileTest, FailedWriteKeepsPreviousContentAndLeavesNoTemporary) {
  write_file_atomically(dir_ / "a.txt", "old");
  EXPECT_THROW(write_file_atomically(dir_ / "a.txt",
                                     [](std::ostream& out) {
                                       out << "partial";
                                       fail("simulated failure");
                                     }),
               Error);
  EXPECT_EQ(read_bytes(dir_ / "a.txt"), "old");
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

// A folder with one file, `name`, holding `content`.
void make_folder(const std::filesystem::path& dir, const std::string& name, const std::string& content) {
  std::filesystem::create_directories(dir);
  std::ofstream(dir / name) << content;
}

TEST_F(AtomicFileTest, PublishDirectoryFillsAMissingOrEmptyTarget) {
  make_folder(dir_ / "a", "x", "new");
  publish_directory(dir_ / "a", dir_ / "out", /*replace=*/false);
  EXPECT_EQ(read_bytes(dir_ / "out" / "x"), "new");
  EXPECT_FALSE(std::filesystem::exists(dir_ / "a"));
  make_folder(dir_ / "b", "y", "newer");
  std::filesystem::create_directories(dir_ / "empty");
  publish_directory(dir_ / "b", dir_ / "empty", /*replace=*/false);
  EXPECT_EQ(read_bytes(dir_ / "empty" / "y"), "newer");
}

TEST_F(AtomicFileTest, PublishDirectoryNeverDeletesWhatItDidNotMake) {
  make_folder(dir_ / "export", "model", "ours");
  make_folder(dir_ / "out", "notes.txt", "the user's");  // appeared after an emptiness check
  std::string message;
  try {
    publish_directory(dir_ / "export", dir_ / "out", /*replace=*/false);
  } catch (const Error& e) {
    message = e.what();
  }
  EXPECT_NE(message.find((dir_ / "out").string() + ": cannot move"), std::string::npos) << message;
  EXPECT_EQ(read_bytes(dir_ / "out" / "notes.txt"), "the user's");
  EXPECT_EQ(read_bytes(dir_ / "export" / "model"), "ours");

  // Asked to replace it, the swap leaves only the new folder.
  publish_directory(dir_ / "export", dir_ / "out", /*replace=*/true);
  EXPECT_EQ(read_bytes(dir_ / "out" / "model"), "ours");
  EXPECT_FALSE(std::filesystem::exists(dir_ / "out" / "notes.txt"));
  EXPECT_FALSE(std::filesystem::exists(dir_ / "export"));
  size_t entries = 0;
  for ([[maybe_unused]] const auto& e : std::filesystem::directory_iterator(dir_)) ++entries;
  EXPECT_EQ(entries, 1u);  // no folder left aside
}

}  // namespace
}  // namespace fibertune
