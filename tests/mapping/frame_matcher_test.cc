// Frame-pair matching is deterministic: the approximate kd-tree search gives the same matches
// whatever the thread's OpenCV random state before it (FLANN shuffles its points with
// cv::theRNG(), which is per thread and consumed by other OpenCV calls).
#include <random>
#include <thread>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include "mapping/frame_matcher.h"

namespace mgps {
namespace {

cv::Mat Descriptors(int n, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<float> u(0.0f, 1.0f);
  cv::Mat m(n, 128, CV_32F);
  for (int r = 0; r < n; ++r) {
    for (int c = 0; c < 128; ++c) m.at<float>(r, c) = u(rng);
    cv::normalize(m.row(r), m.row(r));
  }
  return m;
}

bool Same(const std::vector<FeatureMatch>& a, const std::vector<FeatureMatch>& b) {
  if (a.size() != b.size()) return false;
  for (size_t i = 0; i < a.size(); ++i)
    if (a[i].query != b[i].query || a[i].train != b[i].train || a[i].distance != b[i].distance) return false;
  return true;
}

TEST(FrameMatcher, KdTreeMatchesDoNotDependOnTheThreadsRandomState) {
  // Near-duplicates of half of b in a, so that the ratio test keeps matches; random descriptors
  // in 128 dims make the approximate search miss often, so a different tree shows.
  const cv::Mat b = Descriptors(3000, 1);
  cv::Mat a = Descriptors(3000, 2);
  cv::Mat noise = Descriptors(1500, 3);
  for (int r = 0; r < 1500; ++r) {
    cv::Mat row = b.row(2 * r) + 0.15 * noise.row(r);
    cv::normalize(row, row);
    row.copyTo(a.row(r));
  }
  FrameMatchOptions o;
  ASSERT_GE(a.rows, o.kdtree_min_features);
  // One tree and few checks: the matches depend on the tree, so another shuffle would show.
  o.kdtree_trees = 1;
  o.kdtree_checks = 4;
  const std::vector<FeatureMatch> first = MatchFeatureSets(a, b, o, 11);
  ASSERT_GT(first.size(), 100u);
  for (int k = 0; k < 3; ++k) {
    for (int i = 0; i < 1000 * (k + 1); ++i) cv::theRNG().next();  // what other OpenCV calls do
    EXPECT_TRUE(Same(first, MatchFeatureSets(a, b, o, 11))) << "after " << k + 1 << " draws";
  }
  // And on another thread (its own cv::theRNG()).
  std::vector<FeatureMatch> other;
  std::thread t([&] { other = MatchFeatureSets(a, b, o, 11); });
  t.join();
  EXPECT_TRUE(Same(first, other));
}

}  // namespace
}  // namespace mgps
