// How far a reported pose is from the truth, and the paper's test of a correct pose: the error
// is measured at the frame centre, so that a rigid estimate of a frame whose truth carries a
// scale (camera height) is judged by where the camera is, not by its origin pixel.
#pragma once

#include <Eigen/Core>

#include "core/rigid2.h"

namespace mgps {

// The centre of a width x height frame in its pixels (origin at the top-left pixel's centre).
inline Eigen::Vector2d FrameCentre(int width, int height) {
  return Eigen::Vector2d(0.5 * (width - 1), 0.5 * (height - 1));
}

struct PoseError {
  // Distance between where the estimate and the truth put the frame centre, map px.
  double px = 0;
  // Rotation error, degrees in [0, 180].
  double deg = 0;
};

// The error of map_from_frame `estimate` against `truth` at `centre` (frame px).
PoseError ComputePoseError(const Rigid2& estimate, const Sim2& truth, const Eigen::Vector2d& centre);

// A pose is correct within these thresholds (Zhang et al. 2019: 30 px and 1.5 degrees).
struct CorrectPoseThresholds {
  // Largest position error, map px.
  double max_px = 30.0;
  // Largest rotation error, degrees.
  double max_deg = 1.5;

  bool Check() const { return max_px > 0 && max_deg > 0; }
  bool IsCorrect(const PoseError& e) const { return e.px <= max_px && e.deg <= max_deg; }
};

}  // namespace mgps
