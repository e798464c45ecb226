// Matching of one frame pair (paper section "Image Stitching"): SIFT nearest neighbours with a
// ratio test, 2-point rigid RANSAC, refit on the inliers, then checks that reject a transform the
// map must not absorb (too few inliers, large residual, footprints that do not overlap).
#pragma once

#include <optional>
#include <string>

#include "core/features.h"
#include "core/matching.h"
#include "core/rigid_fit.h"
#include "mapping/pairs.h"

namespace mgps {

struct FrameMatchOptions {
  // Descriptor matching (ratio test).
  MatchOptions match;
  // Frames with at least this many features are matched through a FLANN kd-tree instead of
  // brute force (0 = always brute force); the tree is built with a fixed seed (deterministic).
  int kdtree_min_features = 1500;
  // FLANN kd-trees and leaf checks (as the database: 4 trees, 64 checks; matching
  // frames wants more checks).
  int kdtree_trees = 4;
  int kdtree_checks = 64;
  // Match only the this many strongest features of each frame (0 = all): full-size frames have
  // ~6000, and a few thousand give hundreds of inliers at a fraction of the cost.
  int max_features = 2500;
  // RANSAC of j_from_i (3 px as in the paper); its seed is mixed with the frame ids.
  RansacOptions ransac;
  // Accept a pair only with at least this many inliers.
  int min_inliers = 15;
  // ... and at most this inlier RMS residual, px. (Camera-height jitter makes rigid fits of
  // full-size frames leave 1-2 px, so the default only rejects fits near the RANSAC threshold.)
  double max_rms = 2.5;
  // ... and at least this fraction of inliers among the ratio-test matches.
  double min_inlier_ratio = 0.1;
  // ... and footprints overlapping by at least this fraction of a frame under j_from_i.
  double min_overlap = 0.03;

  bool Check() const;
};

// Why a pair was rejected (kAccepted when it was not).
enum class PairVerdict { kAccepted, kTooFewMatches, kTooFewInliers, kLowInlierRatio, kHighRms, kNoOverlap };
const char* PairVerdictName(PairVerdict v);

// Ratio-test nearest neighbours of a's rows in b: brute force, or a seeded FLANN kd-tree when
// both sets have at least options.kdtree_min_features rows.
std::vector<FeatureMatch> MatchFeatureSets(const cv::Mat& a, const cv::Mat& b,
                                           const FrameMatchOptions& options, uint64_t seed);

// Fraction of a width x height frame's area that frame j covers when frame i's pixels are moved
// by j_from_i (both frames the same size), in [0, 1].
double FootprintOverlap(const Rigid2& j_from_i, int width, int height);

// Matches frames i and j. Returns the pair (kind as given) on success; *verdict says why not.
std::optional<FramePair> MatchFramePair(FrameId i, FrameId j, const FeatureSet& features_i,
                                        const FeatureSet& features_j, int width, int height,
                                        PairKind kind, const FrameMatchOptions& options,
                                        PairVerdict* verdict = nullptr);

}  // namespace mgps
