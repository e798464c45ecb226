#include "core/stats.h"

#include <gtest/gtest.h>

namespace mgps {
namespace {

TEST(UpperMedian, OddCountIsTheMiddleValue) { EXPECT_EQ(UpperMedian({5, 1, 3}), 3); }

TEST(UpperMedian, EvenCountIsTheUpperMiddleValue) {
  EXPECT_EQ(UpperMedian({4, 1, 3, 2}), 3);
  EXPECT_EQ(UpperMedian({2, 1}), 2);
}

TEST(UpperMedian, EmptyGivesTheCallersValue) {
  EXPECT_EQ(UpperMedian({}), 0);
  EXPECT_EQ(UpperMedian({}, -1), -1);
}

TEST(UpperMedian, RobustToOutliers) { EXPECT_EQ(UpperMedian({1, 2, 3, 1e9, -1e9}), 2); }

}  // namespace
}  // namespace mgps
