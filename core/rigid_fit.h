// Least-squares and RANSAC fits of a 2D rigid transform to point correspondences.
#pragma once

#include <cstdint>
#include <functional>
#include <vector>

#include <Eigen/Core>

#include "core/rigid2.h"

namespace mgps {

// The rigid transform minimising sum |dst_i - T src_i|^2 (2D Procrustes, no scale).
// Requires at least 2 correspondences.
Rigid2 FitRigid2(const std::vector<Eigen::Vector2d>& src, const std::vector<Eigen::Vector2d>& dst);

// The similarity minimising sum |dst_i - (s R src_i + t)|^2 (Umeyama 1991). Requires at least 2
// correspondences that are not all at one point.
Sim2 FitSim2(const std::vector<Eigen::Vector2d>& src, const std::vector<Eigen::Vector2d>& dst);

struct RansacOptions {
  // Inlier threshold on |dst - T src|, in dst units (pixels).
  double threshold = 3.0;
  // Upper bound on hypotheses.
  int max_iterations = 1000;
  // Stop early once this confidence of having seen an all-inlier sample is reached.
  double confidence = 0.999;
  // A model needs at least this many inliers to be returned as a success.
  int min_inliers = 8;
  // Seed of the sampler (deterministic results).
  uint64_t seed = 0;
  // Similarity RANSAC only: the scale of an acceptable model (dst units per src unit).
  double min_scale = 0.8;
  double max_scale = 1.25;

  bool Check() const;
};

// What a RANSAC fit of a model (Rigid2, Sim2) found.
template <typename Model>
struct RansacFit {
  bool success = false;
  // dst_from_src, refit by least squares on the inliers.
  Model model;
  // Indices into the correspondence lists.
  std::vector<int> inliers;
  // Root mean square residual of the inliers after the refit.
  double rms = 0.0;
};
using RansacResult = RansacFit<Rigid2>;
using RansacSim2Result = RansacFit<Sim2>;

// 2-point RANSAC for dst = T src, then refit on the inliers (and re-collect them once).
RansacResult RansacRigid2(const std::vector<Eigen::Vector2d>& src,
                          const std::vector<Eigen::Vector2d>& dst, const RansacOptions& options);

// 2-point RANSAC for dst = s R src + t with s in [min_scale, max_scale], then refit on the
// inliers (and re-collect them once). `accept(i, model)`, when given, must also hold for an
// inlier (e.g. the feature orientation agrees with the model's rotation).
RansacSim2Result RansacSim2(const std::vector<Eigen::Vector2d>& src,
                            const std::vector<Eigen::Vector2d>& dst, const RansacOptions& options,
                            const std::function<bool(int, const Sim2&)>& accept = nullptr);

}  // namespace mgps
