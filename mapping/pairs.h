// Verified frame pairs and their `.pairs` file (docs/design.md section 4, docs/mapping.md).
//
// A pair (i, j) holds j_from_i, the rigid transform that moves an ideal pixel of frame i into
// frame j, fitted by RANSAC and refit on its inliers, and those inlier correspondences.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "core/rigid2.h"
#include "datasets/capture.h"

namespace mgps {

// Where a pair comes from: the sequential chain or zig-zag loop closure.
enum class PairKind : uint32_t { kSequential = 0, kLoop = 1 };

// One inlier correspondence: ideal pixel in frame i and in frame j (p_j ~ j_from_i * p_i).
struct Correspondence {
  Eigen::Vector2f in_i = Eigen::Vector2f::Zero();
  Eigen::Vector2f in_j = Eigen::Vector2f::Zero();
};

struct FramePair {
  FrameId i = 0;
  FrameId j = 0;
  PairKind kind = PairKind::kSequential;
  Rigid2 j_from_i;
  std::vector<Correspondence> correspondences;
  // Ratio-test matches before RANSAC (the inliers are correspondences.size()).
  int matches = 0;
  // RMS of |j_from_i * p_i - p_j| over the inliers, pixels.
  double rms = 0.0;

  int inliers() const { return static_cast<int>(correspondences.size()); }
};

// A pair of frames worth matching, with the transform the estimate predicts.
struct LoopCandidate {
  FrameId i = 0;
  FrameId j = 0;
  Rigid2 predicted_j_from_i;
  // Predicted footprint overlap, fraction of a frame.
  double overlap = 0.0;
};

// The content of one `.pairs` file.
struct PairsFile {
  PairKind kind = PairKind::kSequential;
  std::vector<FramePair> pairs;
  // Frames that matched none of the frames they were tried against (sequential file), or
  // candidates that failed verification (loop file, as i j in failed_candidates).
  std::vector<FrameId> unmatched;
  std::vector<std::pair<FrameId, FrameId>> failed_candidates;
  // Loop file: pairs of the sequential file that loop closure overruled (CheckBridges or
  // JudgePlaces in loop_closure.h); the stages after it leave them out.
  std::vector<std::pair<FrameId, FrameId>> overruled;
};

// Binary file: the common header (magic "MGPSPAIR", version 2; 1 is read, without the
// overruled list), then
//   uint32 kind, uint32 n_pairs, uint32 n_unmatched, uint32 n_failed, uint32 n_overruled,
//   n_pairs x { int32 i, int32 j, uint32 kind, int32 matches, float64 theta, tx, ty, rms,
//               uint32 n, n x float32 {xi, yi, xj, yj} },
//   n_unmatched x int32, n_failed x {int32 i, int32 j}, n_overruled x {int32 i, int32 j}.
// A text twin PATH.txt (one line a pair, no correspondences) is written beside it.
void WritePairs(const std::string& path, const PairsFile& file);
// Throws FileError for a missing, foreign, truncated or corrupt file.
PairsFile ReadPairs(const std::string& path);
// The text twin's content ("# i j kind inliers matches rms theta tx ty" lines).
std::string PairsText(const PairsFile& file);


}  // namespace mgps
