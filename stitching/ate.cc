#include "stitching/ate.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <unordered_map>

#include "core/rigid_fit.h"

namespace mgps {

AteResult ComputeAte(const std::vector<Sim2>& estimate, const std::vector<Sim2>& truth,
                     const Eigen::Vector2d& centre) {
  if (estimate.size() != truth.size()) throw std::invalid_argument("ComputeAte: size mismatch");
  AteResult r;
  r.frames = estimate.size();
  if (r.frames < 2) return r;
  std::vector<Eigen::Vector2d> est, tru;
  for (size_t k = 0; k < r.frames; ++k) {
    est.push_back(estimate[k] * centre);
    tru.push_back(truth[k] * centre);
  }
  r.truth_from_estimate = FitRigid2(est, tru);
  double sum2 = 0, sum = 0, rot2 = 0;
  for (size_t k = 0; k < r.frames; ++k) {
    const double e = (r.truth_from_estimate * est[k] - tru[k]).norm();
    r.errors_px.push_back(e);
    sum2 += e * e;
    sum += e;
    r.max_px = std::max(r.max_px, e);
    const double de =
        AngleDistance(r.truth_from_estimate.theta + estimate[k].theta, truth[k].theta) * 180.0 / M_PI;
    rot2 += de * de;
    r.rotation_max_deg = std::max(r.rotation_max_deg, de);
  }
  r.rmse_px = std::sqrt(sum2 / r.frames);
  r.mean_px = sum / r.frames;
  r.rotation_rmse_deg = std::sqrt(rot2 / r.frames);
  return r;
}

AteResult ComputeCaptureAte(const Capture& capture, const std::vector<FramePose>& poses,
                            int component) {
  const std::unordered_map<FrameId, const FrameRecord*> record = capture.FramesById();
  std::vector<Sim2> est;
  std::vector<Sim2> tru;
  for (const FramePose& p : poses) {
    if (component >= 0 && p.component != component) continue;
    auto it = record.find(p.index);
    if (it == record.end() || !it->second->has_truth) continue;
    est.push_back(p.Similarity());
    tru.emplace_back(it->second->truth_scale, it->second->truth_map_from_frame.theta,
                     it->second->truth_map_from_frame.t);
  }
  const CameraModel& c = capture.info.camera;
  return ComputeAte(est, tru, Eigen::Vector2d(c.cx, c.cy));
}

}  // namespace mgps
