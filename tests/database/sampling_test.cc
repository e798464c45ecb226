// Choosing the features a map image keeps: strongest-and-spread selection, and counting the
// overlapping map images that detect a feature again.
#include <random>

#include <gtest/gtest.h>

#include "database/map_database.h"
#include "database/persistence.h"
#include "database/sampling.h"

namespace mgps {
namespace {

TEST(Sampling, StrongestSpreadCoversTheFrameStrongestFirst) {
  // 400 points; the strongest 100 all in the top-left quarter.
  std::vector<float> x, y, s;
  std::mt19937_64 rng(1);
  std::uniform_real_distribution<float> u(0.0f, 1.0f);
  for (int i = 0; i < 400; ++i) {
    const bool strong = i < 100;
    x.push_back(strong ? 320 * u(rng) : 640 * u(rng));
    y.push_back(strong ? 240 * u(rng) : 480 * u(rng));
    s.push_back(strong ? 1.0f + u(rng) : u(rng));
  }
  const std::vector<int> keep = StrongestSpread(x, y, s, 32);
  ASSERT_EQ(keep.size(), 32u);
  EXPECT_TRUE(std::is_sorted(keep.begin(), keep.end()));
  // Spread: every one of the 4 x 4 cells gives points (two rounds of 16), not only the strong corner.
  int in_corner = 0;
  for (int i : keep) in_corner += x[i] < 320 && y[i] < 240;
  EXPECT_LE(in_corner, 16);
  EXPECT_EQ(StrongestSpread(x, y, s, 32), keep);  // deterministic
  EXPECT_EQ(StrongestSpread(x, y, s, 0).size(), 400u);
}

TEST(Persistence, CountsTheOtherImagesThatDetectAFeatureAgain) {
  // Three map images, shifted by 100 px along x; a feature at map (250, 60) is in all three,
  // one at map (20, 60) only in the first.
  std::vector<DatabaseSource> sources(3);
  for (int i = 0; i < 3; ++i) sources[i].map_from_frame = Sim2(1.0, 0.0, Eigen::Vector2d(100.0 * i, 0.0));
  cv::Mat shared = cv::Mat::zeros(1, 128, CV_32F), alone = cv::Mat::zeros(1, 128, CV_32F), other = cv::Mat::zeros(1, 128, CV_32F);
  shared.at<float>(0, 3) = 1.0f;
  alone.at<float>(0, 7) = 1.0f;
  other.at<float>(0, 9) = 1.0f;
  auto feature = [](float x, float y) {
    Keypoint k;
    k.x = x;
    k.y = y;
    k.scale = 10;
    k.response = 0.05f;
    return k;
  };
  const FeatureLoader load = [&](size_t i) {
    FeatureSet f;
    f.keypoints.push_back(feature(250.0f - 100.0f * i + 0.5f * i, 60.0f));  // the shared point, 0.5 px noise
    f.descriptors.push_back(shared);
    // At the same place as image 0's lone feature, image 1 sees another pattern.
    f.keypoints.push_back(feature(i == 0 ? 20.0f : 300.0f, 60.0f));
    f.descriptors.push_back(i == 0 ? alone : other);
    return f;
  };
  const std::vector<std::vector<int>> counts = CountRedetections(sources, load, PersistenceOptions(), 2);
  ASSERT_EQ(counts.size(), 3u);
  for (int i = 0; i < 3; ++i) EXPECT_EQ(counts[i][0], 2) << i;
  EXPECT_EQ(counts[0][1], 0);
  // Images 1 and 2 both see a feature at map (400, 60) and (500, 60): different places.
  EXPECT_EQ(counts[1][1], 0);
}

}  // namespace
}  // namespace mgps
