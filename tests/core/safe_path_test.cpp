#include "core/safe_path.h"

#include <gtest/gtest.h>

#include <fstream>

#include "core/error.h"
#include "core/log.h"
#include "core/temp_dir.h"
#include "support/test_support.h"

namespace fibertune {
namespace {

namespace fs = std::filesystem;

using testing::error_of;  // tests/support/test_support.h

TEST(CheckRelativePath, AcceptsNormalRelativePaths) {
  EXPECT_NO_THROW(check_relative_path("data/chunk-000/file-000.parquet", "x"));
  EXPECT_NO_THROW(check_relative_path("./videos/observation.images.front/a.mp4", "x"));
  EXPECT_NO_THROW(check_relative_path("a..b/c..", "x"));  // dots inside names are not '..'
}

TEST(CheckRelativePath, RefusesWhatLeavesTheFolder) {
  EXPECT_EQ(error_of([] { check_relative_path("/etc/passwd", "info.json: data_path"); }),
            "info.json: data_path: path '/etc/passwd' is absolute; expected a path inside the folder");
  EXPECT_EQ(error_of([] { check_relative_path("videos/k/../../../../X", "v"); }),
            "v: path 'videos/k/../../../../X' climbs out with '..'");
  EXPECT_EQ(error_of([] { check_relative_path("..", "v"); }), "v: path '..' climbs out with '..'");
  EXPECT_EQ(error_of([] { check_relative_path("", "v"); }), "v: the path is empty");
  EXPECT_EQ(error_of([] { check_relative_path(std::string("a\0b", 3), "v"); }),
            "v: path 'a\\x00b' has a control character");
  EXPECT_EQ(error_of([] { check_relative_path("a\x1b[31mb", "v"); }), "v: path 'a\\x1b[31mb' has a control character");
}

TEST(CheckPathComponent, RefusesSeparatorsAndDots) {
  EXPECT_NO_THROW(check_path_component("observation.images.front", "camera"));
  EXPECT_NE(error_of([] { check_path_component("k/../../X", "camera"); }), "(no fibertune::Error)");
  EXPECT_EQ(error_of([] { check_path_component("a/b", "camera"); }),
            "camera: 'a/b' must be a single file name (no '/', not '.')");
  EXPECT_NE(error_of([] { check_path_component(".", "camera"); }), "(no fibertune::Error)");
}

TEST(ResolveUnder, FollowsLinksInsideAndRefusesLinksOut) {
  TempDir dir("fibertune-safe-path");
  const fs::path root = dir.path() / "dataset";
  fs::create_directories(root / "data");
  fs::create_directories(dir.path() / "elsewhere");
  fs::create_directory_symlink("data", root / "inside");
  fs::create_directory_symlink(dir.path() / "elsewhere", root / "outside");
  EXPECT_EQ(resolve_under(root, "data/f.parquet", "x"), root / "data/f.parquet");
  EXPECT_EQ(resolve_under(root, "inside/f.parquet", "x"), root / "inside/f.parquet");
  EXPECT_EQ(error_of([&] { resolve_under(root, "outside/f.parquet", "x"); }),
            "x: path 'outside/f.parquet' leads outside " + root.string() + " through a symbolic link");
  EXPECT_TRUE(lies_under(root, root));
  EXPECT_FALSE(lies_under(root, dir.path() / "dataset2"));  // a sibling sharing the prefix
}

TEST(Printable, EscapesControlCharactersAndKeepsUtf8) {
  EXPECT_EQ(printable("green block"), "green block");
  EXPECT_EQ(printable("caf\xc3\xa9"), "caf\xc3\xa9");
  EXPECT_EQ(printable("a\x1b[2Jb\n"), "a\\x1b[2Jb\\x0a");
  EXPECT_EQ(printable("x\xc2\x9b"
                      "31m"),
            "x\\x9b31m");  // C1 CSI encoded in UTF-8
  EXPECT_EQ(printable("\x7f"), "\\x7f");
}

}  // namespace
}  // namespace fibertune
