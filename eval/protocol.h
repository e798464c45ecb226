// The paper's evaluation protocol (section "Evaluation"), which needs no ground truth: from the
// predicted pose of a query, find the map image that overlaps it most, match ALL SIFT features
// of the two (not only those in the database), fit their relative pose, and fail the prediction
// if there are too few correspondences or if the fitted pose differs from the predicted one by
// more than 30 px (4.8 mm at paper scale) or 1.5 degrees.
#pragma once

#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "core/features.h"
#include "core/matching.h"
#include "core/pose_error.h"
#include "core/rigid2.h"
#include "core/rigid_fit.h"
#include "datasets/capture.h"
#include "datasets/work_dir.h"

namespace mgps {

// The map images a prediction is checked against: their poses, size and full features.
class MapView {
 public:
  struct Image {
    FrameId id = 0;
    std::string name;  // for reports
    Rigid2 map_from_frame;
    // Scale of the frame in the map (camera height; mapping estimates it, 1 when unknown).
    double scale = 1.0;
  };
  // load(k) returns the full features of image k (ideal pixels); called at most once per image.
  MapView(std::vector<Image> images, int width, int height,
          std::function<FeatureSet(size_t)> load);

  // A capture's frames with their map poses (ReadMapPoses: the truth or a poses.csv, every
  // component) and their WORK/features/*.feat. Throws FileError for a missing .feat.
  static std::unique_ptr<MapView> FromCapture(const Capture& capture, const std::string& work_dir,
                                              const MapPosesSource& poses);
  // A Micro-GPS dataset root: database.txt poses; features are extracted from the images.
  static std::unique_ptr<MapView> FromMicroGps(const std::string& root, const SiftOptions& sift);

  // The image whose footprint shares most of the query's footprint under map_from_query, and
  // that shared fraction in [0, 1]; -1 when none overlaps.
  int MostOverlapping(const Rigid2& map_from_query, double* fraction) const;
  const Image& image(size_t k) const { return images_[k]; }
  size_t size() const { return images_.size(); }
  // Thread-safe, cached.
  std::shared_ptr<const FeatureSet> Features(size_t k) const;
  int width() const { return width_; }
  int height() const { return height_; }

 private:
  std::vector<Image> images_;
  int width_, height_;
  std::function<FeatureSet(size_t)> load_;
  mutable std::mutex mutex_;
  mutable std::vector<std::shared_ptr<const FeatureSet>> cache_;
};

struct ProtocolOptions {
  // A prediction fails when the fitted pose is farther than thresholds.max_px at the frame
  // centre, or turned more than thresholds.max_deg (the paper's 30 px and 1.5 degrees, the same
  // test as against ground truth).
  CorrectPoseThresholds thresholds;
  // ... or fewer RANSAC inliers than this support the fit.
  int min_correspondences = 10;
  // Minimum shared footprint of query and map image to attempt the check.
  double min_overlap = 0.05;
  MatchOptions match;
  // Fit a similarity (the query's camera height may differ from the map image's by the scale
  // bounds of `ransac`) and compare its rigid pose at the frame centre, as locate reports it.
  bool similarity = true;
  RansacOptions ransac;

  bool Check() const;
};

struct ProtocolVerdict {
  bool pass = false;
  // Why it failed ("no overlapping map image", "too few correspondences", "translation",
  // "rotation"); empty when passed.
  std::string reason;
  int map_image = -1;
  double overlap = 0.0;
  int correspondences = 0;
  // Fitted map_from_query (meaningful when correspondences were found).
  Rigid2 fitted;
  // Differences between fitted and predicted, at the frame centre.
  double translation_px = 0.0;
  double rotation_deg = 0.0;
};

// Checks one prediction. query: the query's full features (ideal pixels).
ProtocolVerdict VerifyPrediction(const FeatureSet& query, const Rigid2& predicted_map_from_query,
                                 const MapView& map, const ProtocolOptions& options);


}  // namespace mgps
