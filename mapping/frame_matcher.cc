#include "mapping/frame_matcher.h"
#include "core/options.h"

#include <algorithm>
#include <cmath>
#include <iostream>
#include <memory>
#include <vector>

#include <cstdlib>
#include <mutex>

#include <opencv2/flann.hpp>
#include <opencv2/imgproc.hpp>

namespace mgps {

bool FrameMatchOptions::Check() const {
  if (min_inliers < 2) return OptionError("match: min-inliers must be >= 2");
  if (!(max_rms > 0)) return OptionError("match: max-rms must be positive");
  if (!(min_inlier_ratio >= 0 && min_inlier_ratio <= 1))
    return OptionError("match: min-inlier-ratio must be in [0, 1]");
  if (max_features < 0) return OptionError("match: max-features must be >= 0");
  if (kdtree_min_features < 0 || kdtree_trees < 1 || kdtree_checks < 1)
    return OptionError("match: kdtree-min-features must be >= 0, kdtree trees and checks >= 1");
  if (!(min_overlap >= 0 && min_overlap <= 1)) return OptionError("match: min-overlap must be in [0, 1]");
  return match.Check() && ransac.Check();
}

const char* PairVerdictName(PairVerdict v) {
  switch (v) {
    case PairVerdict::kAccepted: return "accepted";
    case PairVerdict::kTooFewMatches: return "too few matches";
    case PairVerdict::kTooFewInliers: return "too few inliers";
    case PairVerdict::kLowInlierRatio: return "low inlier ratio";
    case PairVerdict::kHighRms: return "high residual";
    case PairVerdict::kNoOverlap: return "footprints do not overlap";
  }
  return "?";
}

std::vector<FeatureMatch> MatchFeatureSets(const cv::Mat& a, const cv::Mat& b,
                                           const FrameMatchOptions& options, uint64_t seed) {
  const bool tree = options.kdtree_min_features > 0 && a.rows >= options.kdtree_min_features &&
                    b.rows >= options.kdtree_min_features;
  if (!tree || options.match.cross_check) return MatchDescriptors(a, b, options.match);
  std::vector<FeatureMatch> out;
  cv::Mat indices, dists;
  {
    // FLANN draws its random split dimensions from std::rand and shuffles the points with
    // OpenCV's per-thread cv::theRNG(): seed both and build under a lock so that the tree, and
    // with it the matches, depend on neither thread timing nor what the thread drew before.
    static std::mutex rand_mutex;
    std::unique_ptr<cv::flann::Index> index;
    {
      std::lock_guard<std::mutex> lock(rand_mutex);
      std::srand(static_cast<unsigned>(seed ^ (seed >> 32)));
      cv::theRNG() = cv::RNG(seed);
      index.reset(new cv::flann::Index(b, cv::flann::KDTreeIndexParams(options.kdtree_trees)));
    }
    index->knnSearch(a, indices, dists, 2, cv::flann::SearchParams(options.kdtree_checks));
  }
  const double r2 = options.match.ratio * options.match.ratio;  // FLANN gives squared L2
  for (int q = 0; q < a.rows; ++q) {
    const int best = indices.at<int>(q, 0);
    const float d0 = dists.at<float>(q, 0), d1 = dists.at<float>(q, 1);
    if (best < 0 || indices.at<int>(q, 1) < 0) continue;
    if (!(d0 < r2 * d1)) continue;
    out.push_back({q, best, std::sqrt(d0)});
  }
  return out;
}

double FootprintOverlap(const Rigid2& j_from_i, int width, int height) {
  const double x0 = -0.5, y0 = -0.5, x1 = width - 0.5, y1 = height - 0.5;
  std::vector<cv::Point2f> a = {{float(x0), float(y0)}, {float(x1), float(y0)},
                                {float(x1), float(y1)}, {float(x0), float(y1)}};
  std::vector<cv::Point2f> b;
  for (const cv::Point2f& p : a) {
    const Eigen::Vector2d q = j_from_i * Eigen::Vector2d(p.x, p.y);
    b.emplace_back(float(q.x()), float(q.y()));
  }
  std::vector<cv::Point2f> inter;
  const float area = cv::intersectConvexConvex(a, b, inter, true);
  return area <= 0 ? 0.0 : area / ((x1 - x0) * (y1 - y0));
}

namespace {

// The strongest `n` features (by response, ties by index), or all.
FeatureSet Strongest(const FeatureSet& f, int n) {
  if (n <= 0 || static_cast<int>(f.size()) <= n) return f;
  std::vector<int> order(f.size());
  for (size_t k = 0; k < order.size(); ++k) order[k] = static_cast<int>(k);
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) {
    return f.keypoints[a].response > f.keypoints[b].response;
  });
  order.resize(n);
  std::sort(order.begin(), order.end());
  FeatureSet out;
  out.descriptors.create(n, f.descriptors.cols, f.descriptors.type());
  for (int k = 0; k < n; ++k) {
    out.keypoints.push_back(f.keypoints[order[k]]);
    f.descriptors.row(order[k]).copyTo(out.descriptors.row(k));
  }
  return out;
}

}  // namespace

std::optional<FramePair> MatchFramePair(FrameId i, FrameId j, const FeatureSet& features_i,
                                        const FeatureSet& features_j, int width, int height,
                                        PairKind kind, const FrameMatchOptions& options,
                                        PairVerdict* verdict) {
  if (options.max_features > 0 && (static_cast<int>(features_i.size()) > options.max_features ||
                                   static_cast<int>(features_j.size()) > options.max_features)) {
    FrameMatchOptions all = options;
    all.max_features = 0;
    return MatchFramePair(i, j, Strongest(features_i, options.max_features),
                          Strongest(features_j, options.max_features), width, height, kind, all, verdict);
  }
  PairVerdict v = PairVerdict::kAccepted;
  RansacOptions ransac = options.ransac;
  ransac.seed = options.ransac.seed ^ (uint64_t(uint32_t(i)) * 0x9E3779B97F4A7C15ull) ^
                (uint64_t(uint32_t(j)) * 0xC2B2AE3D27D4EB4Full);
  ransac.min_inliers = std::max(2, std::min(ransac.min_inliers, options.min_inliers));
  PairFit fit;
  fit.matches = MatchFeatureSets(features_i.descriptors, features_j.descriptors, options, ransac.seed);
  {
    std::vector<Eigen::Vector2d> src, dst;
    for (const FeatureMatch& m : fit.matches) {
      src.emplace_back(features_i.keypoints[m.query].x, features_i.keypoints[m.query].y);
      dst.emplace_back(features_j.keypoints[m.train].x, features_j.keypoints[m.train].y);
    }
    fit.ransac = RansacRigid2(src, dst, ransac);
  }
  std::optional<FramePair> out;
  if (static_cast<int>(fit.matches.size()) < options.min_inliers) {
    v = PairVerdict::kTooFewMatches;
  } else if (!fit.ransac.success || static_cast<int>(fit.ransac.inliers.size()) < options.min_inliers) {
    v = PairVerdict::kTooFewInliers;
  } else if (fit.ransac.inliers.size() < options.min_inlier_ratio * fit.matches.size()) {
    v = PairVerdict::kLowInlierRatio;
  } else if (fit.ransac.rms > options.max_rms) {
    v = PairVerdict::kHighRms;
  } else if (FootprintOverlap(fit.ransac.model, width, height) < options.min_overlap) {
    v = PairVerdict::kNoOverlap;
  } else {
    FramePair p;
    p.i = i;
    p.j = j;
    p.kind = kind;
    p.j_from_i = fit.ransac.model;
    p.rms = fit.ransac.rms;
    p.matches = static_cast<int>(fit.matches.size());
    for (int k : fit.ransac.inliers) {
      const FeatureMatch& m = fit.matches[k];
      const Keypoint& a = features_i.keypoints[m.query];
      const Keypoint& b = features_j.keypoints[m.train];
      p.correspondences.push_back({Eigen::Vector2f(a.x, a.y), Eigen::Vector2f(b.x, b.y)});
    }
    out = std::move(p);
  }
  if (verdict) *verdict = v;
  return out;
}

}  // namespace mgps
