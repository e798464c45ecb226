// mgps's own SIFT scale space (core/sift_scale_space.h) and the first_octave 0 path of
// ExtractSift: descriptors against OpenCV's for the same keypoints on the same pyramid, the
// rigid conventions, a blob's position, the keypoint budget and determinism.
#include <algorithm>
#include <cmath>

#include <gtest/gtest.h>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

#include "core/features.h"
#include "tests/core/sift_test_util.h"
#include "core/matching.h"
#include "core/sift_scale_space.h"
#include "core/stats.h"

namespace mgps {
namespace {

using ::mgps::testing::Blobs;

SiftOptions Own() {
  SiftOptions o;
  o.first_octave = 0;
  return o;
}

// OpenCV's compute() on keypoints of octave >= 0 builds its pyramid without upsampling, as
// ours: then the two descriptors of a keypoint should nearly agree.
TEST(SiftScaleSpace, DescriptorsAgreeWithOpenCvsOnTheSameKeypoints) {
  const cv::Mat image = Blobs(640, 512, 3);
  const SiftScaleSpace space(image, 3, 1.6, 0);
  std::vector<cv::KeyPoint> kps = space.Orient(space.Detect(0.04, 10));
  ASSERT_GT(kps.size(), 200u);
  const cv::Mat ours = space.Describe(kps);
  std::vector<cv::KeyPoint> theirs_kps = kps;
  cv::Mat theirs;
  cv::SIFT::create()->compute(image, theirs_kps, theirs);
  ASSERT_EQ(theirs.rows, ours.rows);
  double sum = 0, worst = 1;
  std::vector<double> cosines;
  for (int r = 0; r < ours.rows; ++r) {
    const double c = ours.row(r).dot(theirs.row(r)) / (cv::norm(ours.row(r)) * cv::norm(theirs.row(r)));
    cosines.push_back(c);
    sum += c;
    worst = std::min(worst, c);
  }
  std::sort(cosines.begin(), cosines.end());
  const double mean = sum / ours.rows, tenth = cosines[cosines.size() / 10];
  RecordProperty("mean_cosine", std::to_string(mean));
  std::cout << "descriptor cosine ours vs OpenCV: mean " << mean << ", 10th percentile " << tenth << ", worst "
            << worst << " over " << ours.rows << " keypoints\n";
  EXPECT_GT(mean, 0.99);
  EXPECT_GT(tenth, 0.98);
  // ExtractSift's own path samples the windows every second pixel: close to every pixel.
  const cv::Mat half = space.Describe(kps, 2);
  double half_sum = 0;
  for (int r = 0; r < ours.rows; ++r)
    half_sum += ours.row(r).dot(half.row(r)) / (cv::norm(ours.row(r)) * cv::norm(half.row(r)));
  std::cout << "descriptor cosine step 2 vs step 1: mean " << half_sum / ours.rows << "\n";
  EXPECT_GT(half_sum / ours.rows, 0.99);
}

TEST(SiftScaleSpace, AngleAndPositionFollowTheRigidConvention) {
  ::mgps::testing::ExpectRotationFollowsTheRigidConvention(Own());
}

// The same frame through OpenCV's SIFT and ours matches as the identity.
TEST(SiftScaleSpace, SameGeometryAsOpenCvsSift) {
  const cv::Mat image = Blobs(640, 512, 2);
  const FeatureSet a = ExtractSift(image, SiftOptions()), b = ExtractSift(image, Own());
  const PairFit fit = FitFramePair(a, b, MatchOptions(), RansacOptions());
  ASSERT_TRUE(fit.ransac.success);
  EXPECT_GT(fit.ransac.inliers.size(), 50u);
  EXPECT_NEAR(fit.ransac.model.theta, 0.0, 0.005);
  EXPECT_NEAR(fit.ransac.model.t.norm(), 0.0, 0.5);
  std::vector<double> ratios;
  for (int i : fit.ransac.inliers) {
    const FeatureMatch& mt = fit.matches[i];
    ratios.push_back(b.keypoints[mt.train].scale / a.keypoints[mt.query].scale);
  }
  ASSERT_FALSE(ratios.empty());
  EXPECT_NEAR(UpperMedian(ratios), 1.0, 0.05);
}

TEST(SiftScaleSpace, KeypointOfABlobIsAtTheBlob) {
  for (double downscale : {1.0, 0.5}) {
    SiftOptions o = Own();
    o.downscale = downscale;
    EXPECT_LT(::mgps::testing::NearestKeypointToABlob(o), 0.05) << "downscale " << downscale;
  }
}

// Without a budget every orientation of every keypoint is kept, as OpenCV's SIFT keeps them (a
// keypoint with two dominant orientations is two features), and the adaptive rule counts them.
TEST(SiftScaleSpace, WithoutABudgetEveryOrientationIsKept) {
  const cv::Mat image = Blobs(640, 512, 5);
  SiftOptions o = Own();
  o.downscale = 1.0;
  o.min_features_per_mpx = 0;
  const SiftScaleSpace space(image, o.octave_layers, o.sigma, 0);
  const std::vector<cv::KeyPoint> points = space.Detect(o.contrast_threshold, o.edge_threshold);
  const size_t oriented = space.Orient(points).size();
  ASSERT_GT(oriented, points.size() + 20);  // the texture has keypoints of two orientations
  EXPECT_EQ(ExtractSift(image, o).size(), oriented);
  // The adaptive rule counts oriented keypoints: a trigger between the two counts leaves the
  // frame alone.
  o.min_features_per_mpx = (points.size() + oriented) / 2 / (1e-6 * image.total());
  o.min_contrast_threshold = 0.005;
  EXPECT_EQ(ExtractSift(image, o).size(), oriented);
}

TEST(SiftScaleSpace, BudgetGridOctavesAndDeterminism) {
  const cv::Mat image = Blobs(640, 512, 7);
  SiftOptions o = Own();
  o.downscale = 1.0;
  o.min_features_per_mpx = 0;
  const FeatureSet every = ExtractSift(image, o);
  o.max_features = 100;
  o.keypoint_grid = 4;
  const FeatureSet kept = ExtractSift(image, o);
  ASSERT_GT(every.size(), 200u);
  EXPECT_EQ(kept.size(), 100u);
  EXPECT_EQ(kept.descriptors.rows, 100);
  // Every kept keypoint and descriptor is one of the full extraction's.
  for (size_t i = 0; i < kept.size(); ++i) EXPECT_TRUE(::mgps::testing::IsOneOf(every, kept, i, 1e-6)) << "keypoint " << i;
  const FeatureSet again = ExtractSift(image, o);
  ASSERT_EQ(again.size(), kept.size());
  EXPECT_EQ(cv::norm(again.descriptors - kept.descriptors), 0.0);
  // Fewer octaves: only the small scales remain.
  SiftOptions two = o;
  two.max_features = 0;
  two.keypoint_grid = 0;
  two.octaves = 2;
  const FeatureSet small = ExtractSift(image, two);
  ASSERT_GT(small.size(), 0u);
  float largest = 0;
  for (const Keypoint& k : small.keypoints) largest = std::max(largest, k.scale);
  // Octave 1 at downscale 1: sigma up to 1.6 * 2^(4/3) * 2 px, the diameter twice that.
  EXPECT_LT(largest, 2 * 1.6 * std::pow(2.0, 4.0 / 3) * 2 + 1e-3);
  EXPECT_LT(small.size(), every.size());
  SiftOptions bad = two;
  bad.first_octave = -1;
  EXPECT_FALSE(bad.Check());  // OpenCV's SIFT cannot stop at an octave
}

}  // namespace
}  // namespace mgps
