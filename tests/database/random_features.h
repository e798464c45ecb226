// Random descriptors and features for the database tests that need no real images: the same
// generator for the database files, shards and mutation tests.
#pragma once

#include <cstdint>
#include <random>
#include <vector>

#include <opencv2/core.hpp>

#include "core/features.h"
#include "database/map_database.h"
#include "database/pca.h"

namespace mgps::testing {

// n unit rows of 128 dims, uniform in [0, 1) (every `strong_every`-th dim times `strong`) before
// normalizing, from `seed`.
inline cv::Mat RandomUnitDescriptors(int n, uint64_t seed, int strong_every, float strong) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<float> u(0.0f, 1.0f);
  cv::Mat m(n, 128, CV_32F);
  for (int r = 0; r < n; ++r) {
    for (int c = 0; c < 128; ++c) m.at<float>(r, c) = u(rng) * (c % strong_every == 0 ? strong : 1.0f);
    cv::normalize(m.row(r), m.row(r));
  }
  return m;
}

// n keypoints uniform over a width x height frame, orientation in [-3, 3), scale in
// [3, 3 + max_extra_scale), response in [0, 1), from `seed`.
inline std::vector<Keypoint> RandomKeypoints(int n, uint64_t seed, float width, float height,
                                             float max_extra_scale) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<float> u(0.0f, 1.0f);
  std::vector<Keypoint> keypoints;
  for (int k = 0; k < n; ++k)
    keypoints.push_back({u(rng) * width, u(rng) * height, u(rng) * 6 - 3, 3 + u(rng) * max_extra_scale, u(rng)});
  return keypoints;
}

// The features of fake map image i of a 640 x 512 camera: n descriptors of seed 10 + i
// (RandomUnitDescriptors with every `strong_every`-th dim 3 times as strong) and n keypoints of
// seed 20 + i, scales up to 43 px.
inline FeatureSet FakeImageFeatures(size_t i, int n, int strong_every) {
  FeatureSet f;
  f.descriptors = RandomUnitDescriptors(n, 10 + i, strong_every, 3.0f);
  f.keypoints = RandomKeypoints(n, 20 + i, 640, 512, 40);
  return f;
}

// The database of fake 640 x 512 map images at `sources`: image i has FakeImageFeatures(i, n,
// strong_every).
inline MapDatabase FakeMapDatabase(const std::vector<DatabaseSource>& sources, int n, int strong_every,
                                   const PcaBasis& basis, const BuildDbOptions& options) {
  MapDatabase db = BuildMapDatabase(
      sources, [n, strong_every](size_t i) { return FakeImageFeatures(i, n, strong_every); }, basis, options);
  db.frame_width = 640;
  db.frame_height = 512;
  return db;
}

}  // namespace mgps::testing
