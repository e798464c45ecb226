// SIFT test helpers. Blobs: blobby random texture, smoothed uniform noise with sharp-ish structure,
// deterministic in its seed.
#pragma once
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>

#include <vector>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "core/features.h"
#include "core/matching.h"
#include "core/rigid2.h"

namespace mgps::testing {

inline cv::Mat Blobs(int w, int h, uint64_t seed) {
  cv::RNG rng(seed);
  cv::Mat noise(h / 4, w / 4, CV_32F);
  rng.fill(noise, cv::RNG::UNIFORM, 0, 255);
  cv::Mat up;
  cv::resize(noise, up, cv::Size(w, h), 0, 0, cv::INTER_CUBIC);
  cv::GaussianBlur(up, up, cv::Size(0, 0), 1.5);
  cv::Mat out;
  up.convertTo(out, CV_8U);
  return out;
}

// The distance from a Gaussian blob's centre (100, 90) in a 200x200 image to the nearest
// keypoint SIFT finds with `options`, full-resolution px (1e9 if none).
inline double NearestKeypointToABlob(const SiftOptions& options) {
  cv::Mat im(200, 200, CV_8U);
  const double cx = 100.0, cy = 90.0;
  for (int y = 0; y < im.rows; ++y)
    for (int x = 0; x < im.cols; ++x) {
      const double r2 = (x - cx) * (x - cx) + (y - cy) * (y - cy);
      im.at<uchar>(y, x) = static_cast<uchar>(40 + 180 * std::exp(-r2 / (2 * 36.0)));
    }
  double best = 1e9;
  for (const Keypoint& k : ExtractSift(im, options).keypoints) best = std::min(best, std::hypot(k.x - cx, k.y - cy));
  return best;
}

// True if keypoint i of `kept` (position, scale, angle) and its descriptor (within tol) are
// one of `every`'s: what a subset extraction must keep.
inline bool IsOneOf(const FeatureSet& every, const FeatureSet& kept, size_t i, double tol) {
  const Keypoint& k = kept.keypoints[i];
  for (size_t j = 0; j < every.size(); ++j) {
    const Keypoint& e = every.keypoints[j];
    if (e.x == k.x && e.y == k.y && e.scale == k.scale && e.angle == k.angle &&
        cv::norm(every.descriptors.row(static_cast<int>(j)), kept.descriptors.row(static_cast<int>(i))) < tol)
      return true;
  }
  return false;
}

// Extracts `options` from a Blobs image and from the image turned by 0.5 rad about its centre
// (p' = R(a) (p - c) + c), and checks the rigid convention: the pair's fitted pose is that turn
// and matched keypoints' angles differ by it. Returns the first image's features.
inline FeatureSet ExpectRotationFollowsTheRigidConvention(const SiftOptions& options) {
  const cv::Mat image = Blobs(640, 512, 1);
  const double a = 0.5;
  Rigid2 rot(a, 0, 0);
  const Eigen::Vector2d c(319.5, 255.5);
  rot.t = c - rot.R() * c;
  const Eigen::Matrix3d m = rot.ToMatrix();
  cv::Mat affine = (cv::Mat_<double>(2, 3) << m(0, 0), m(0, 1), m(0, 2), m(1, 0), m(1, 1), m(1, 2));
  cv::Mat rotated;
  cv::warpAffine(image, rotated, affine, image.size(), cv::INTER_CUBIC, cv::BORDER_REFLECT);
  const FeatureSet f0 = ExtractSift(image, options), f1 = ExtractSift(rotated, options);
  EXPECT_GT(f0.size(), 100u);
  const PairFit fit = FitFramePair(f0, f1, MatchOptions(), RansacOptions());
  EXPECT_TRUE(fit.ransac.success);
  if (!fit.ransac.success) return f0;
  EXPECT_GT(fit.ransac.inliers.size(), 50u);
  EXPECT_NEAR(fit.ransac.model.theta, a, 0.01);
  EXPECT_NEAR((fit.ransac.model.t - rot.t).norm(), 0.0, 1.0);
  std::vector<double> diffs;
  for (int i : fit.ransac.inliers) {
    const FeatureMatch& mt = fit.matches[i];
    diffs.push_back(WrapAngle(f1.keypoints[mt.train].angle - f0.keypoints[mt.query].angle));
  }
  std::nth_element(diffs.begin(), diffs.begin() + diffs.size() / 2, diffs.end());
  EXPECT_NEAR(diffs[diffs.size() / 2], a, 0.05);
  return f0;
}

}  // namespace mgps::testing
