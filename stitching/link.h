// The `mgps link` stage: region linking. Each connected part of each region (a "piece") gets a
// map_from_region from the frames it shares with other pieces (their corners must land on the
// same map pixels) and the matches that cross pieces, solved as one small bundle problem over
// the pieces. Frames then get global poses map_from_frame = map_from_region * region_from_frame,
// taken from the region that owns them (its core).
//
// Pieces that nothing links become separate maps: the match graph fell apart, and each
// component is its own map (numbered by size, 0 = largest) rather than one map with a wrong join.
#pragma once

#include <opencv2/core.hpp>

#include <string>
#include <vector>

#include "core/progress.h"
#include "datasets/capture.h"
#include "mapping/pairs.h"
#include "datasets/pose_table.h"
#include "stitching/ate.h"
#include "stitching/bundle.h"
#include "stitching/regions.h"

namespace mgps {

struct LinkOptions {
  // The small problem over pieces (robust loss, rejection of bad links).
  BundleOptions bundle;
  // RunLinkStage also writes map 0 as a TUM trajectory, WORK/poses.tum (for evo).
  bool tum = false;

  bool Check() const;
};

struct RegionPiece {
  int region = 0;
  int part = 0;
  // map_from_region of this piece (a similarity: regions normalize their scale separately).
  Sim2 map_from_region;
  // Map (component) it ended in.
  int map = 0;
  size_t frames = 0;
};

struct LinkResult {
  // Global poses in capture order: component = map, region = owner region, residual = RMS over
  // the frame's kept correspondences in the global map.
  std::vector<FramePose> poses;
  std::vector<RegionPiece> pieces;
  // Frames per map, map 0 the largest.
  std::vector<size_t> map_sizes;
  // Frames of the capture without a pose (matched nothing), and why (RunLinkStage fills it,
  // one per unposed frame: "too few keypoints (N)" when a frame has fewer keypoints than a pair
  // needs inliers; "blurred (sharpness S of the capture's median, N keypoints)" when its
  // sharpness (UnposedSharpness) is below half the capture's; else "no verified pair (N
  // keypoints): no overlap found").
  std::vector<FrameId> unposed;
  std::vector<std::string> unposed_reason;
  int unposed_few_keypoints = 0;
  int unposed_blurred = 0;
  int links = 0;
  double seconds = 0.0;
};

// Sharpness of a frame image: the mean squared Laplacian of the image reduced by 2 (noise
// counts less there), over the squared mean level so that exposure does not count.
double FrameSharpness(const cv::Mat& gray);

// The `# unposed frame ID: REASON` comments of a poses.csv, in file order.
struct UnposedFrame {
  FrameId index = 0;
  std::string reason;
};
std::vector<UnposedFrame> ReadUnposedFrames(const std::string& poses_path);

// Links solved regions. Pairs rejected by any region's solve are left out of the residuals.
LinkResult LinkRegions(const Capture& capture, const std::vector<RegionPoses>& regions,
                       const std::vector<FramePair>& pairs, const LinkOptions& options);

// Micro-GPS database.txt of one map: per frame its image path (relative to the capture folder)
// and the row-major 3x3 map_from_frame [s R t; 0 0 1] (s = the frame's scale, ~1).
void WriteMicroGpsDatabase(const std::string& path, const Capture& capture,
                           const std::vector<FramePose>& poses, int map);

struct LinkStageOptions {
  // The capture folder and its work folder (regions/ and graph/ read, poses.csv written).
  std::string capture;
  std::string work;
  // Regions given to `mgps optimize`.
  int regions = 1;
  // Use WORK/graph/loops.pairs for crossing links and residuals (off: sequential pairs only).
  bool use_loops = true;
  // How the regions are linked.
  LinkOptions link;

  bool Check() const;
};

// The linking's result and, where the capture has ground truth, map 0's ATE against it.
struct LinkStageSummary : LinkResult {
  bool has_truth = false;
  AteResult ate;
  double mm_per_px = 0;
};

// Reads WORK/regions/0..regions-1.poses and the pairs, writes WORK/poses.csv and
// WORK/database.txt (map 0), and WORK/poses.tum with link.tum (it reports no progress).
LinkStageSummary RunLinkStage(const LinkStageOptions& options, const StageProgress& progress = {});

// Map `map` of the poses as a TUM trajectory (datasets/trajectory.h), times from the capture.
void WritePosesTum(const std::string& path, const Capture& capture, const std::vector<FramePose>& poses, int map = 0);

}  // namespace mgps
