// Localization of a single frame in the map with no initial guess (paper, "Localization" and
// "Precise Voting"):
//   1. SIFT of the query, projected with the database's PCA basis;
//   2. 1-NN of each feature in the FLANN kd-tree of its scale group;
//   3. each match proposes map_from_frame = map_from_feature_db * inverse(frame_from_feature_q)
//      and votes for where the query's origin lands, on a grid of cell_px cells;
//   4. the matches of the strongest peaks go through 2-point rigid RANSAC, refit on inliers;
//   5. a verdict: localized only when the best hypothesis is significant (enough inliers, small
//      inlier RMS, orientations consistent, unlikely by chance) and distinct from the best
//      competing hypothesis. A query that fails says why; it never reports a guess.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/camera.h"
#include "core/features.h"
#include "core/rigid2.h"
#include "database/map_database.h"

namespace mgps {

struct LocateOptions {
  // FLANN randomized kd-trees per scale group (paper: 4).
  int flann_trees = 4;
  // FLANN leaves checked per search (paper: 64).
  int flann_checks = 64;
  // Also search the neighbouring scale group when the query scale is within this relative
  // distance of a group cut (0 = only the feature's own group, as the paper; 0.15 finds ~15%
  // more true matches on feature-poor ground, measured in docs/database.md).
  double scale_margin = 0.15;
  // Voting grid cell, map px (paper: 50).
  double cell_px = 50.0;
  // Distinct vote peaks verified by RANSAC; the best verified one wins.
  int candidate_peaks = 3;
  // Cells around a peak whose matches go to RANSAC (1 = the 3 x 3 block: origins on a cell
  // border split their votes).
  int peak_neighbourhood = 1;
  // RANSAC inlier threshold, px (paper: 5).
  double ransac_threshold_px = 5.0;
  // RANSAC hypotheses (paper: 1000).
  int ransac_iterations = 1000;
  // Inliers must also agree in feature orientation with the fitted rotation, degrees.
  double max_angle_error_deg = 20.0;
  // Verdict: at least this many inliers.
  int min_inliers = 6;
  // Verdict: inlier RMS residual at most this, px (chance inliers spread over the r = 5 px disc
  // have RMS r / sqrt 2 = 3.5 px; true ones 0.5-3 px, the most on big frames whose camera height
  // differs a little from the map's: a rigid fit leaves that scale in the residuals).
  double max_rms_px = 3.5;
  // Verdict: inliers at least this multiple of the best competing hypothesis' inliers.
  double min_distinctness = 2.0;
  // Verdict: log10 of the expected number of chance hypotheses this good at most this.
  double max_log10_nfa = -6.0;
  // Seed of RANSAC (deterministic results).
  uint64_t seed = 7;
  // SIFT of the query (must match the database's settings).
  SiftOptions sift;

  bool Check() const;
};

// Seconds spent in each step of one query.
struct LocateTimings {
  double features = 0;    // image read + SIFT (+ undistortion)
  double projection = 0;  // PCA projection
  double search = 0;      // FLANN 1-NN
  double voting = 0;      // votes and peaks
  double ransac = 0;      // RANSAC, refit and verdict
  double total = 0;
};

struct LocateResult {
  bool localized = false;
  // Why the verdict is "not localized" (empty when localized).
  std::string reason;
  // The best hypothesis (meaningful only when localized; never report it otherwise).
  Rigid2 map_from_frame;
  int features = 0;
  int matches = 0;
  int peak_votes = 0;
  int second_peak_votes = 0;
  int inliers = 0;
  // Inliers of the best competing (different pose) hypothesis.
  int second_inliers = 0;
  double rms_px = 0;
  double log10_nfa = 0;
  // In [0, 1]: (1 - min(1, NFA)) * (1 - second_inliers / inliers).
  double confidence = 0;
  LocateTimings timings;
};

// The vote origins of one query, for heat maps (paper Fig. 6).
struct VoteMap {
  std::vector<Eigen::Vector2f> origins;
  // Cell of the winning peak's centre, map px.
  Eigen::Vector2d peak = Eigen::Vector2d::Zero();
};

class Localizer {
 public:
  // Builds one FLANN index per scale group (deterministic: seeded by db.seed). Keeps a
  // reference to db, which must outlive the localizer.
  Localizer(const MapDatabase& db, const LocateOptions& options);
  ~Localizer();
  Localizer(const Localizer&) = delete;
  Localizer& operator=(const Localizer&) = delete;

  // Localizes query features (ideal pixels). Thread-safe. votes, when given, gets the votes.
  LocateResult Locate(const FeatureSet& query, VoteMap* votes = nullptr) const;
  // Reads the image, extracts SIFT (undistorting with camera when given) and localizes.
  // Throws FileError for an unreadable image.
  LocateResult LocateImage(const std::string& path, const CameraModel* camera,
                           VoteMap* votes = nullptr) const;

  const MapDatabase& database() const { return db_; }
  // Seconds spent building the indices.
  double index_seconds() const { return index_seconds_; }

 private:
  struct Index;
  const MapDatabase& db_;
  LocateOptions options_;
  std::vector<std::unique_ptr<Index>> groups_;
  double map_area_px2_ = 1.0;
  double index_seconds_ = 0.0;
};

// A voting heat map over the map's extent (log-scaled counts, JET colours, the peak circled),
// CV_8UC3, at least min_side px on its longer side.
cv::Mat RenderVoteHeatMap(const MapDatabase& db, const VoteMap& votes, double cell_px,
                          int min_side = 600);

}  // namespace mgps
