#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <thread>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/core/utility.hpp>
#include <opencv2/imgproc.hpp>

#include "core/features.h"
#include "tests/core/sift_test_util.h"
#include "core/matching.h"

namespace mgps {
namespace {

using ::mgps::testing::Blobs;

TEST(Sift, AngleAndPositionFollowTheRigidConvention) {
  const FeatureSet f0 = ::mgps::testing::ExpectRotationFollowsTheRigidConvention(SiftOptions());
  for (const Keypoint& k : f0.keypoints) {
    EXPECT_GE(k.x, -1.0f);
    EXPECT_LE(k.x, 640.0f);
    EXPECT_GT(k.scale, 0.0f);
  }
  for (int r = 0; r < f0.descriptors.rows; r += 50)
    EXPECT_NEAR(cv::norm(f0.descriptors.row(r)), 1.0, 1e-5);
}

TEST(Sift, FullResolutionCoordinatesDoNotDependOnDownscale) {
  const cv::Mat image = Blobs(640, 512, 2);
  SiftOptions half, full;
  full.downscale = 1.0;
  const FeatureSet a = ExtractSift(image, half), b = ExtractSift(image, full);
  // The same image at two SIFT scales: the fitted relation must be the identity.
  const PairFit fit = FitFramePair(a, b, MatchOptions(), RansacOptions());
  ASSERT_TRUE(fit.ransac.success);
  EXPECT_NEAR(fit.ransac.model.theta, 0.0, 0.005);
  EXPECT_NEAR(fit.ransac.model.t.norm(), 0.0, 0.5);
}

// A Gaussian blob at a known position: its keypoint lands on it at full resolution, whatever
// the downscale (no half-pixel convention error).
TEST(Sift, KeypointOfABlobIsAtTheBlob) {
  for (double downscale : {1.0, 0.5}) {
    SiftOptions o;
    o.downscale = downscale;
    EXPECT_LT(::mgps::testing::NearestKeypointToABlob(o), 0.05) << "downscale " << downscale;
  }
}

TEST(Sift, BlankImageHasNoFeatures) {
  const cv::Mat blank(256, 256, CV_8U, cv::Scalar(128));
  const FeatureSet f = ExtractSift(blank, SiftOptions());
  EXPECT_EQ(f.size(), 0u);
  EXPECT_EQ(f.descriptors.rows, 0);
}

}  // namespace
}  // namespace mgps

namespace mgps {
namespace {

// The same blobby texture at 1/contrast of its range around mid-gray (smooth, faint ground).
cv::Mat Faint(const cv::Mat& image, double contrast) {
  cv::Mat out;
  image.convertTo(out, CV_8U, contrast, 128.0 * (1.0 - contrast));
  return out;
}

TEST(Sift, AdaptiveContrastFindsKeypointsOnFaintGround) {
  const cv::Mat faint = Faint(Blobs(640, 480, 5), 0.06);
  SiftOptions fixed;
  fixed.min_features_per_mpx = 0;
  SiftOptions adaptive;  // the defaults
  const FeatureSet few = ExtractSift(faint, fixed);
  const FeatureSet many = ExtractSift(faint, adaptive);
  EXPECT_LT(few.size(), 100u) << "the faint test image is not faint enough";
  EXPECT_GE(many.size(), 100u);
  // The rule reaches its target and stops there: strongest keypoints only.
  EXPECT_LE(many.size(),
            static_cast<size_t>(std::ceil(adaptive.min_features_per_mpx * adaptive.adaptive_fill * 640 * 480 * 1e-6)));
  ASSERT_EQ(many.descriptors.rows, static_cast<int>(many.size()));
  for (int r = 0; r < many.descriptors.rows; ++r) EXPECT_NEAR(cv::norm(many.descriptors.row(r)), 1.0, 1e-4);
  // The keypoints found at the fixed threshold are among the adaptive ones, descriptors alike.
  size_t found = 0;
  for (size_t i = 0; i < few.size(); ++i)
    for (size_t j = 0; j < many.size(); ++j)
      if (std::abs(few.keypoints[i].x - many.keypoints[j].x) < 1e-3 && std::abs(few.keypoints[i].y - many.keypoints[j].y) < 1e-3 &&
          std::abs(few.keypoints[i].scale - many.keypoints[j].scale) < 1e-3) {
        EXPECT_LT(cv::norm(few.descriptors.row(static_cast<int>(i)) - many.descriptors.row(static_cast<int>(j))), 1e-3);
        ++found;
        break;
      }
  EXPECT_GE(found, few.size() * 9 / 10);
}

TEST(Sift, AdaptiveContrastLeavesRichGroundAlone) {
  const cv::Mat rich = Blobs(640, 480, 6);
  SiftOptions fixed;
  fixed.min_features_per_mpx = 0;
  const FeatureSet a = ExtractSift(rich, fixed);
  const FeatureSet b = ExtractSift(rich, SiftOptions());
  ASSERT_GE(a.size(), static_cast<size_t>(SiftOptions().min_features_per_mpx * 640 * 480 * 1e-6));
  // Enough keypoints at the normal threshold: the same features, no explosion.
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) EXPECT_EQ(a.keypoints[i].x, b.keypoints[i].x);
  EXPECT_EQ(cv::norm(a.descriptors - b.descriptors), 0.0);
}

TEST(Sift, KeypointGridKeepsTheStrongestSpreadOverTheFrame) {
  // Strong structure only in the left half, faint structure in the right half: the strongest
  // keypoints all lie left; the grid gives the right half its share.
  cv::Mat image = Blobs(640, 512, 7);
  cv::Mat right = image(cv::Rect(320, 0, 320, 512));
  Faint(right.clone(), 0.35).copyTo(right);
  SiftOptions all;
  all.min_features_per_mpx = 0;
  const FeatureSet every = ExtractSift(image, all);
  SiftOptions strongest = all;
  strongest.max_features = 100;
  SiftOptions spread = strongest;
  spread.keypoint_grid = 4;
  const FeatureSet a = ExtractSift(image, strongest), b = ExtractSift(image, spread);
  ASSERT_GT(every.size(), 200u);
  EXPECT_EQ(a.size(), 100u);
  EXPECT_EQ(b.size(), 100u);
  EXPECT_EQ(b.descriptors.rows, 100);
  auto right_share = [](const FeatureSet& f) {
    int n = 0;
    for (const Keypoint& k : f.keypoints) n += k.x >= 320;
    return n;
  };
  EXPECT_GE(right_share(b), 40);  // 8 of the 16 cells, 6 keypoints each, where they exist
  EXPECT_GT(right_share(b), right_share(a));
  // Every kept keypoint and its descriptor is one of the full extraction's.
  for (size_t i = 0; i < b.size(); ++i) EXPECT_TRUE(::mgps::testing::IsOneOf(every, b, i, 1e-5)) << "keypoint " << i;
  // Deterministic.
  const FeatureSet c = ExtractSift(image, spread);
  ASSERT_EQ(c.size(), b.size());
  EXPECT_EQ(cv::norm(c.descriptors - b.descriptors), 0.0);
}

}  // namespace
}  // namespace mgps

namespace mgps {
namespace {

bool SameFeatures(const FeatureSet& a, const FeatureSet& b) {
  if (a.size() != b.size() || a.dim() != b.dim()) return false;
  for (size_t i = 0; i < a.size(); ++i) {
    const Keypoint &p = a.keypoints[i], &q = b.keypoints[i];
    if (p.x != q.x || p.y != q.y || p.angle != q.angle || p.scale != q.scale || p.response != q.response) return false;
  }
  return a.descriptors.empty() || cv::norm(a.descriptors, b.descriptors, cv::NORM_INF) == 0;
}

TEST(Sift, SameFeaturesWhateverOpenCvsThreadCount) {
  // The stages turn OpenCV's threads off while they run frames in parallel; wherever they are
  // on (a library caller), SIFT must give the same keypoints in the same order, bit for bit.
  const cv::Mat image = Blobs(640, 512, 4);
  SiftOptions o;
  const int saved = cv::getNumThreads();
  cv::setNumThreads(1);
  const FeatureSet one = ExtractSift(image, o);
  cv::setNumThreads(4);
  const FeatureSet four = ExtractSift(image, o);
  // The adaptive pass (a smooth frame, the second detection at a lower threshold) too.
  cv::Mat smooth;
  cv::GaussianBlur(image, smooth, cv::Size(0, 0), 6);
  const FeatureSet smooth_four = ExtractSift(smooth, o);
  cv::setNumThreads(1);
  const FeatureSet smooth_one = ExtractSift(smooth, o);
  cv::setNumThreads(saved);
  ASSERT_GT(one.size(), 100u);
  EXPECT_TRUE(SameFeatures(one, four));
  EXPECT_TRUE(SameFeatures(smooth_one, smooth_four));
  EXPECT_GT(smooth_one.size(), 0u);
}

// ExtractSift of image on a thread of its own: what it gives with nothing remembered.
FeatureSet ExtractOnAFreshThread(const cv::Mat& image, const SiftOptions& o) {
  FeatureSet out;
  std::thread([&] { out = ExtractSift(image, o); }).join();
  return out;
}

TEST(Sift, AfterSmoothFramesTheLowPassGoesFirstAndTheFeaturesStayTheSame) {
  // Faint frames need the adaptive pass; a rich one in between does not (the order the thread
  // sees them in decides only which pass runs first).
  std::vector<cv::Mat> frames;
  for (int seed : {5, 6, 7}) frames.push_back(Faint(Blobs(640, 480, seed), 0.06));
  frames.push_back(Blobs(640, 480, 6));
  frames.push_back(Faint(Blobs(640, 480, 8), 0.06));
  frames.push_back(Faint(Blobs(640, 480, 9), 0.06));
  SiftOptions budget, spread;
  budget.max_features = 150;
  spread.max_features = 150;
  spread.keypoint_grid = 4;
  for (const SiftOptions& o : {SiftOptions(), budget, spread}) {
    std::vector<SiftPasses> before, after;
    std::vector<FeatureSet> warm;
    std::thread([&] {
      for (const cv::Mat& f : frames) {
        before.push_back(ThreadSiftPasses());
        warm.push_back(ExtractSift(f, o));
        after.push_back(ThreadSiftPasses());
      }
    }).join();
    for (size_t k = 0; k < frames.size(); ++k) {
      const FeatureSet cold = ExtractOnAFreshThread(frames[k], o);
      EXPECT_TRUE(SameFeatures(warm[k], cold)) << "frame " << k << ", max_features " << o.max_features;
      EXPECT_GT(cold.size(), 50u) << "frame " << k;
    }
    auto firsts = [&](size_t k) { return after[k].first - before[k].first; };
    auto lows = [&](size_t k) { return after[k].low - before[k].low; };
    // The first two faint frames: both detections; the third: the low one alone.
    EXPECT_EQ(firsts(0), 1);
    EXPECT_EQ(lows(0), 1);
    EXPECT_EQ(firsts(1), 1);
    EXPECT_EQ(firsts(2), 0) << "the low pass did not go first after two smooth frames";
    EXPECT_EQ(lows(2), 1);
    // The rich frame after them: the low pass first, then the first one, which it needed.
    EXPECT_EQ(firsts(3), 1);
    EXPECT_EQ(lows(3), 1);
    // ... and it resets the count: the next faint frame runs both again.
    EXPECT_EQ(firsts(4), 1);
    EXPECT_EQ(firsts(5), 1);
  }
}

TEST(Sift, ATinyImageIsAClearError) {
  // Not OpenCV's resize assertion: a message saying the size and the least SIFT takes.
  SiftOptions o;
  for (const cv::Size size : {cv::Size(1, 1), cv::Size(31, 400), cv::Size(400, 20)}) {
    try {
      ExtractSift(cv::Mat(size, CV_8U, cv::Scalar(90)), o);
      ADD_FAILURE() << size << " accepted";
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(std::to_string(size.width) + "x" + std::to_string(size.height)),
                std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("too small for SIFT"), std::string::npos) << e.what();
    }
  }
  EXPECT_EQ(SiftImageProblem(32, 32, o), "");
  EXPECT_NO_THROW(ExtractSift(cv::Mat(32, 32, CV_8U, cv::Scalar(90)), o));
}

}  // namespace
}  // namespace mgps
