// Persistence of map features (paper, "Database Construction", refined): a feature that the
// overlapping map images detect again, at the same ground point with a similar scale and
// descriptor, was repeatable under a change of view and light, so it is the one worth keeping
// in a database of 50 per image. Needs only the map poses (truth, poses.csv or database.txt).
#pragma once

#include <functional>
#include <vector>

#include "core/features.h"

namespace mgps {

struct DatabaseSource;  // map_database.h
using FeatureLoader = std::function<FeatureSet(size_t source_index)>;

struct PersistenceOptions {
  // Only the strongest this many keypoints of an image are scored (the others count 0).
  int candidates = 1000;
  // Two detections are the same ground point within this distance in the map, px, plus this
  // fraction of the feature's scale.
  double position_tolerance_px = 2.0;
  double position_tolerance_scale = 0.05;
  // ... with scales within this ratio ...
  double max_scale_ratio = 1.25;
  // ... and unit descriptors at most this far apart (L2; the same point seen twice is 0.1-0.4
  // away, unrelated SIFT descriptors ~1).
  double max_descriptor_distance = 0.5;

  bool Check() const;
};

// For every source, per keypoint of its features, the number of OTHER map images that detect
// it again. Loads every source once (in parallel over `threads`), keeping only the candidates'
// positions and 8-bit descriptors. Deterministic.
std::vector<std::vector<int>> CountRedetections(const std::vector<DatabaseSource>& sources,
                                                const FeatureLoader& load,
                                                const PersistenceOptions& options, int threads);

}  // namespace mgps
