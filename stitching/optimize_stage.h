// The `mgps optimize` stage: region-wise bundle optimization with Ceres.
//
// Reads WORK/graph/{sequential,loops}.pairs and initial_poses.csv, cuts the capture into regions
// (regions.h), and optimizes one region (--region R, one job each) or all of them in turn.
// Writes WORK/regions/<R>.poses (+ .csv). Each region is initialized by chaining its own pairs.
#pragma once

#include <string>
#include <vector>

#include "core/progress.h"
#include "datasets/capture.h"
#include "mapping/pairs.h"
#include "stitching/bundle.h"
#include "stitching/regions.h"

namespace mgps {

struct OptimizeStageOptions {
  // The capture folder and its work folder (graph/ read, regions/ written).
  std::string capture;
  std::string work;
  // How the capture is cut into regions (the same values must be given to every job and link).
  RegionOptions regions;
  // Region to optimize (-1 = all, one after another).
  int region = -1;
  // The Ceres problem and pair rejection.
  BundleOptions bundle;
  // Use WORK/graph/loops.pairs (off: sequential pairs only).
  bool use_loops = true;

  bool Check() const;
};

struct RegionSolve {
  RegionPoses poses;
  BundleResult bundle;
  size_t pairs = 0;
};

// Sequential pairs, plus loop pairs when asked, less the sequential pairs that loop closure
// overruled (throws FileError if a needed file is missing).
std::vector<FramePair> LoadAllPairs(const std::string& work_dir, bool use_loops);

// Optimizes one region from the given pairs (those with both frames in the region are used).
RegionSolve OptimizeRegion(const Region& region, int num_regions, const std::vector<FramePair>& pairs,
                           const BundleOptions& options);

struct OptimizeStageSummary {
  // The solved regions, in region order (each also written to WORK/regions/).
  std::vector<RegionSolve> regions;
};

// Runs the stage (it reports no progress: a region's solve is one Ceres call).
OptimizeStageSummary RunOptimizeStage(const OptimizeStageOptions& options, const StageProgress& progress = {});

}  // namespace mgps
