#include "datasets/trajectory.h"

#include <cmath>
#include <cstdio>
#include <sstream>

#include "core/binary_io.h"
#include "core/error.h"
#include "core/pose_error.h"

namespace mgps {

TrajectoryPose CameraPose(double time_s, const Rigid2& map_from_frame, int width, int height) {
  TrajectoryPose p;
  p.time_s = time_s;
  p.centre_px = map_from_frame * FrameCentre(width, height);
  p.theta = map_from_frame.theta;
  return p;
}

std::string TumText(const std::vector<TrajectoryPose>& poses, double mm_per_px, const std::string& comment) {
  std::ostringstream t;
  if (!comment.empty()) t << "# " << comment << "\n";
  t << "# timestamp tx ty tz qx qy qz qw (s, m; map plane z = 0, heading about z)\n";
  const double m = mm_per_px * 1e-3;
  char line[256];
  for (const TrajectoryPose& p : poses) {
    const double half = 0.5 * p.theta;
    std::snprintf(line, sizeof(line), "%.6f %.9f %.9f 0 0 0 %.12f %.12f\n", p.time_s, p.centre_px.x() * m,
                  p.centre_px.y() * m, std::sin(half), std::cos(half));
    t << line;
  }
  return t.str();
}

std::vector<TrajectoryPose> ReadTum(const std::string& path, double mm_per_px) {
  std::istringstream in(ReadFileBytes(path));
  std::vector<TrajectoryPose> out;
  std::string line;
  int n = 0;
  const double m = mm_per_px * 1e-3;
  while (std::getline(in, line)) {
    ++n;
    if (line.empty() || line[0] == '#') continue;
    std::istringstream f(line);
    double v[8];
    std::string extra;
    for (double& x : v)
      if (!(f >> x) || !std::isfinite(x)) throw FileError(path + ":" + std::to_string(n), "expected 8 finite numbers");
    if (f >> extra) throw FileError(path + ":" + std::to_string(n), "more than 8 fields");
    const double norm = std::sqrt(v[4] * v[4] + v[5] * v[5] + v[6] * v[6] + v[7] * v[7]);
    if (std::abs(norm - 1) > 1e-6) throw FileError(path + ":" + std::to_string(n), "quaternion is not of unit length");
    if (std::abs(v[4]) > 1e-6 || std::abs(v[5]) > 1e-6)
      throw FileError(path + ":" + std::to_string(n), "rotation is not about the z axis (not a ground-plane pose)");
    TrajectoryPose p;
    p.time_s = v[0];
    p.centre_px = Eigen::Vector2d(v[1] / m, v[2] / m);
    p.theta = 2 * std::atan2(v[6], v[7]);
    out.push_back(p);
  }
  return out;
}

}  // namespace mgps
