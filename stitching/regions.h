// Regions: a capture cut into overlapping parts that are optimized independently (separate jobs,
// `make -j`) and then linked (link.h). docs/mapping.md, "Regions".
//
// Zig-zag captures are cut by sweeps: a new sweep starts where the chained heading turns by more
// than 90 degrees. Each region owns a run of consecutive sweeps (its core) and also takes
// `overlap_sweeps` sweeps on each side, so neighbouring regions share whole sweeps. A capture with
// fewer sweeps than regions is cut into runs of frames instead.
#pragma once

#include <string>
#include <vector>

#include "datasets/capture.h"
#include "datasets/pose_table.h"
#include "stitching/bundle.h"

namespace mgps {

struct RegionOptions {
  // Number of regions (1 = the whole capture in one problem).
  int regions = 1;
  // Sweeps (or frame runs) each region takes beyond its core on either side.
  int overlap_sweeps = 1;

  bool Check() const;
};

struct Region {
  int id = 0;
  // Frames of the region, capture order, core and overlap.
  std::vector<FrameId> frames;
  // The frames this region owns (each frame of the capture is owned by exactly one region).
  std::vector<FrameId> core;
};

// Sweeps of a capture from the chained poses: runs of consecutive frames (capture order); a
// sweep ends where the heading turns by more than 90 deg, where the motion reverses against the
// sweep's first step (a sweep driven backwards), or where the component changes.
std::vector<std::vector<FrameId>> DetectSweeps(const Capture& capture,
                                               const std::vector<FramePose>& poses);

// The partition; deterministic for its inputs. Fewer regions come back if there are too few
// frames.
std::vector<Region> PartitionRegions(const Capture& capture, const std::vector<FramePose>& poses,
                                     const RegionOptions& options);

// The optimized poses of one region: region_from_frame per frame (component = connected part
// within the region, region = id), which frames are core, and the pairs the solve rejected.
struct RegionPoses {
  int region = 0;
  int num_regions = 1;
  std::vector<FramePose> poses;
  std::vector<bool> core;
  std::vector<std::pair<FrameId, FrameId>> rejected_pairs;
};

// Binary file: the common header (magic "MGPSREGP", version 1), then int32 region,
// int32 num_regions, uint32 n, uint32 n_rejected, n x {int32 index, int32 part, uint32 core,
// float64 x, y, theta, residual, scale}, n_rejected x {int32 i, int32 j}. Text twin PATH.csv
// (pose_table.h columns plus core).
void WriteRegionPoses(const std::string& path, const RegionPoses& region);
RegionPoses ReadRegionPoses(const std::string& path);

}  // namespace mgps
