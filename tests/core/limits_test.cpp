#include "core/limits.h"

#include <gtest/gtest.h>

#include <cstdlib>
#include <string>

#include "core/error.h"
#include "support/test_support.h"

namespace fibertune {
namespace {

using testing::error_of;  // tests/support/test_support.h

TEST(Limits, SetLimitChangesThisProcessAndTheChildrensEnvironment) {
  ScopedLimits restore;
  ::unsetenv("FIBERTUNE_LIMITS");
  set_limit("decode_max_ratio=256");
  set_limit("json_max_depth=100");
  EXPECT_EQ(limits().decode_max_ratio, 256u);
  EXPECT_EQ(limits().json_max_depth, 100u);
  EXPECT_EQ(std::string(std::getenv("FIBERTUNE_LIMITS")), "decode_max_ratio=256,json_max_depth=100");
  ::unsetenv("FIBERTUNE_LIMITS");
}

TEST(Limits, BadAssignmentsNameTheLimitAndTheKnownOnes) {
  ScopedLimits restore;
  const auto unknown = error_of([] { set_limit("decode_ratio=2"); });
  EXPECT_NE(unknown.find("--limit: unknown limit 'decode_ratio' (known: json_max_depth, "), std::string::npos)
      << unknown;
  EXPECT_EQ(error_of([] { set_limit("decode_max_ratio"); }), "--limit: expected NAME=VALUE, got 'decode_max_ratio'");
  for (const char* value : {"", "-3", "0", "12x", "99999999999999999999999"})
    EXPECT_EQ(error_of([&] { set_limit(std::string("npy_max_dims=") + value); }),
              std::string("--limit: limit 'npy_max_dims' needs a positive integer, got '") + value + "'");
  EXPECT_EQ(limits().npy_max_dims, Limits{}.npy_max_dims);
}

TEST(Limits, ScopedLimitsRestoresTheProcessLimits) {
  {
    ScopedLimits l;
    l->pickle_max_depth = 3;
    EXPECT_EQ(limits().pickle_max_depth, 3u);
  }
  EXPECT_EQ(limits().pickle_max_depth, Limits{}.pickle_max_depth);
}

TEST(DecodeBudget, AllowsTheFloorOrTheRatioTimesTheFileAndNamesTheLimit) {
  ScopedLimits l;
  l->decode_floor_bytes = 1000;
  l->decode_max_ratio = 10;
  EXPECT_EQ(DecodeBudget("small", 20).allowance(), 1000u);                  // the floor
  EXPECT_EQ(DecodeBudget("large", 500).allowance(), 5000u);                 // 10x the file
  EXPECT_EQ(DecodeBudget("huge", ~uint64_t{0}).allowance(), ~uint64_t{0});  // no overflow

  DecodeBudget budget("data/file-000.parquet", 20);
  budget.take(600, "column 'a'");
  budget.take(400, "column 'b'");
  EXPECT_EQ(budget.left(), 0u);
  EXPECT_EQ(error_of([&] { budget.take(1, "column 'c' page 3"); }),
            "data/file-000.parquet: column 'c' page 3 needs 1 more bytes, over the decode budget of 1000 bytes "
            "for a file of 20 bytes (the decode_floor_bytes limit; raise it with --limit decode_floor_bytes=N)");
  DecodeBudget large("large.parquet", 500);
  EXPECT_NE(error_of([&] { large.take(5001, "all"); }).find("(the decode_max_ratio limit;"), std::string::npos);
}

TEST(Limits, ValuesListsEveryLimit) {
  const auto values = limit_values();
  ASSERT_EQ(values.size(), 12u);
  EXPECT_EQ(values.front().first, "json_max_depth");
  EXPECT_EQ(values.front().second, 64u);
}

}  // namespace
}  // namespace fibertune
