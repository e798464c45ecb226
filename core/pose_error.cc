#include "core/pose_error.h"

#include <cmath>

namespace mgps {

PoseError ComputePoseError(const Rigid2& estimate, const Sim2& truth, const Eigen::Vector2d& centre) {
  PoseError e;
  e.px = (estimate * centre - truth * centre).norm();
  e.deg = AngleDistance(estimate.theta, truth.theta) * 180.0 / M_PI;
  return e;
}

}  // namespace mgps
