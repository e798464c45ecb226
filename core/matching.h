// Descriptor matching between two feature sets: nearest neighbour with Lowe's ratio test.
#pragma once

#include <vector>

#include <opencv2/core.hpp>

#include "core/features.h"
#include "core/rigid_fit.h"

namespace mgps {

struct FeatureMatch {
  int query = 0;  // row in the first set
  int train = 0;  // row in the second set
  float distance = 0.0f;
};

struct MatchOptions {
  // Keep a match when best < ratio * second best (Lowe: 0.8).
  double ratio = 0.8;
  // Also require the match to be mutual (best in both directions).
  bool cross_check = false;

  bool Check() const;
};

// Brute-force L2 nearest neighbours of each row of a in b.
std::vector<FeatureMatch> MatchDescriptors(const cv::Mat& a, const cv::Mat& b,
                                           const MatchOptions& options);

// The relative pose of two frames from their features: matches, then 2-point RANSAC on the
// keypoint positions. Returns b_from_a (a keypoint of frame a lands in frame b). Keypoints are
// taken as given (undistort them first if the camera has distortion).
// With similarity, the RANSAC fits b_from_a = s R a + t (scale within the options' bounds, for
// frames whose camera height differs) into `similarity`, and ransac.model is that similarity's
// rigid part at a's frame centre `centre` (the rigid pose that puts the centre where it
// belongs, turned as it is).
struct PairFit {
  RansacResult ransac;
  Sim2 similarity;
  std::vector<FeatureMatch> matches;  // all ratio-test matches; ransac.inliers index into them
};
PairFit FitFramePair(const FeatureSet& a, const FeatureSet& b, const MatchOptions& match_options,
                     const RansacOptions& ransac_options, bool similarity = false,
                     const Eigen::Vector2d& centre = Eigen::Vector2d::Zero());

}  // namespace mgps
