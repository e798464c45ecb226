// SIFT test helpers. Blobby random texture: smoothed uniform noise with sharp-ish structure,
// deterministic in its seed.
#pragma once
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
