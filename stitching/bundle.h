// Bundle optimization of rigid frame poses from pair correspondences (paper "Image Stitching").
//
// Unknowns: x, y, theta per node (a frame, or a region when linking); one robust residual per
// correspondence (pose_cost.h); SPARSE_NORMAL_CHOLESKY with SuiteSparse. The set-up (which nodes,
// initial poses, which are held constant) is data in BundleSetup, separate from the solve.
//
// Robustness: a robust loss bounds each correspondence's pull; after a solve, whole pairs whose
// residual stays large are rejected as wrong transforms and the problem is solved again, so a
// wrong pair is dropped rather than absorbed. Every connected part of the remaining pairs with no
// constant node gets its first node held constant (the gauge).
#pragma once

#include <map>
#include <set>
#include <string>
#include <vector>

#include "core/rigid2.h"
#include "mapping/pairs.h"

namespace mgps {

struct BundleOptions {
  // Estimate a relative scale per node too (camera-height changes; off = x, y, theta only).
  bool estimate_scale = true;
  // Prior log(scale) = 0 per node, as a fraction of the stiffness its own correspondences give
  // its scale (sum of |p - their centroid|^2). The scale gauge is the constant node (scale 1),
  // and each part is rescaled afterwards so that its scales have geometric mean 1. Too weak a
  // prior lets a long strip bend through small per-frame scale errors, too strong a one keeps
  // a real height jitter out: 1e-3 took the ATE of a 1,102-frame 3 m sweep of 640x480 frames
  // from 1.25 to 0.62 px RMSE and of 1 m wood from 1.79 to 0.55 px, and cost 0.03 px on the
  // 1280x1024 demo map (docs/mapping.md).
  double scale_prior = 1e-3;
  // Robust loss on each correspondence residual: cauchy, huber or none.
  std::string loss = "cauchy";
  // Scale of the robust loss, px (residuals below it count fully).
  double loss_scale = 2.0;
  // A pair whose RMS residual after a solve exceeds this (px) is a rejection candidate.
  double max_pair_rms = 4.0;
  // Rounds of pair rejection and re-solve at most (0 = keep every pair).
  int rejection_rounds = 4;
  // Ceres iterations per solve at most.
  int max_iterations = 100;
  // Ceres function tolerance (relative cost change that ends a solve).
  double function_tolerance = 1e-8;
  // Ceres threads (0 = all).
  int threads = 0;

  bool Check() const;
};

// The problem set-up: nodes, their initial poses, the gauge, the pairs.
struct BundleSetup {
  // Initial map_from_node of every node in the problem.
  std::map<FrameId, Rigid2> initial;
  // Nodes held constant (may be empty: then the gauge is chosen per connected part).
  std::set<FrameId> constant;
  // Pairs whose both nodes are in `initial` (others are ignored); owned by the caller.
  std::vector<const FramePair*> pairs;
};

struct BundleResult {
  // Optimized map_from_node of every node connected by a kept pair, and its scale (1 when
  // scale is not estimated): a node point p lands at scale * R p + t.
  std::map<FrameId, Rigid2> poses;
  std::map<FrameId, double> scales;
  // Per setup.pairs entry: RMS residual under the final poses (px, -1 if ignored) and whether
  // the pair was rejected.
  std::vector<double> pair_rms;
  std::vector<bool> rejected;
  // RMS residual of each node over its kept correspondences, px.
  std::map<FrameId, double> node_rms;
  // Connected part of each node over the kept pairs, numbered by first node (0, 1, ...).
  std::map<FrameId, int> part;
  // Nodes held constant in the end (given plus gauge).
  std::set<FrameId> constant;
  int num_parts = 0;
  int num_rejected = 0;
  size_t residuals = 0;
  int iterations = 0;
  double initial_cost = 0.0;
  double final_cost = 0.0;
  double solve_seconds = 0.0;
  bool converged = false;
  // Ceres' brief report of the last solve.
  std::string report;
};

// Builds and solves the problem, with rejection rounds. Deterministic.
BundleResult SolveBundle(const BundleSetup& setup, const BundleOptions& options);

// RMS of |map_from_i p - map_from_j q| over a pair's correspondences under the given poses.
double PairRms(const FramePair& pair, const Sim2& map_from_i, const Sim2& map_from_j);

}  // namespace mgps
