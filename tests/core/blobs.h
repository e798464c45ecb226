// SIFT test helpers. Blobby random texture: smoothed uniform noise with sharp-ish structure,
// deterministic in its seed.
#pragma once
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "core/features.h"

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

}  // namespace mgps::testing
