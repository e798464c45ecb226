// Absolute trajectory error: estimated frame poses against ground truth after the SE(2)
// alignment that minimizes the squared distances of the frame centres (2D Procrustes).
// Reusable by the evaluation module.
#pragma once

#include <vector>

#include "core/rigid2.h"
#include "datasets/capture.h"
#include "datasets/pose_table.h"

namespace mgps {

struct AteResult {
  size_t frames = 0;
  // Frame-centre position errors after alignment, map pixels.
  double rmse_px = 0.0;
  double mean_px = 0.0;
  double max_px = 0.0;
  // Heading errors after alignment, degrees.
  double rotation_rmse_deg = 0.0;
  double rotation_max_deg = 0.0;
  // truth_map_from_estimated_map.
  Rigid2 truth_from_estimate;
  // Per-frame centre error, px (same order as the inputs).
  std::vector<double> errors_px;
};

// estimate[k] and truth[k] are map_from_frame of the same frame (scale 1 for rigid estimates); `centre` is the frame point
// compared (usually the image centre in ideal pixels). Needs at least 2 frames.
AteResult ComputeAte(const std::vector<Sim2>& estimate, const std::vector<Sim2>& truth,
                     const Eigen::Vector2d& centre);

// ATE of the poses of one map (component) against the capture's ground truth; frames without
// truth are skipped. component < 0 takes every pose (useful only when there is one map).
AteResult ComputeCaptureAte(const Capture& capture, const std::vector<FramePose>& poses,
                            int component = 0);

}  // namespace mgps
