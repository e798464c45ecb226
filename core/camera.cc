#include "core/camera.h"

#include <cmath>
#include <iostream>

namespace mgps {

CameraModel CameraModel::Nominal(int width, int height, double mm_per_px, double height_mm) {
  CameraModel c;
  c.width = width;
  c.height = height;
  c.mm_per_px = mm_per_px;
  c.height_mm = height_mm;
  c.fx = c.fy = height_mm / mm_per_px;
  c.cx = (width - 1) * 0.5;
  c.cy = (height - 1) * 0.5;
  return c;
}

bool CameraModel::HasDistortion() const {
  return k1 != 0.0 || k2 != 0.0 || p1 != 0.0 || p2 != 0.0 || k3 != 0.0;
}

Eigen::Vector2d CameraModel::Distort(const Eigen::Vector2d& ideal_px) const {
  const double x = (ideal_px.x() - cx) / fx;
  const double y = (ideal_px.y() - cy) / fy;
  const double r2 = x * x + y * y;
  const double radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
  const double xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
  const double yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
  return Eigen::Vector2d(xd * fx + cx, yd * fy + cy);
}

Eigen::Vector2d CameraModel::Undistort(const Eigen::Vector2d& distorted_px) const {
  if (!HasDistortion()) return distorted_px;
  const double xd = (distorted_px.x() - cx) / fx;
  const double yd = (distorted_px.y() - cy) / fy;
  double x = xd, y = yd;
  for (int iter = 0; iter < 20; ++iter) {
    const double r2 = x * x + y * y;
    const double radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
    const double dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
    const double dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
    const double nx = (xd - dx) / radial;
    const double ny = (yd - dy) / radial;
    const bool converged = std::abs(nx - x) < 1e-12 && std::abs(ny - y) < 1e-12;
    x = nx;
    y = ny;
    if (converged) break;
  }
  return Eigen::Vector2d(x * fx + cx, y * fy + cy);
}

void CameraModel::UndistortPoints(std::vector<float>* xs, std::vector<float>* ys) const {
  if (!HasDistortion()) return;
  for (size_t i = 0; i < xs->size(); ++i) {
    const Eigen::Vector2d p = Undistort(Eigen::Vector2d((*xs)[i], (*ys)[i]));
    (*xs)[i] = static_cast<float>(p.x());
    (*ys)[i] = static_cast<float>(p.y());
  }
}

bool CameraModel::Check() const {
  auto fail = [](const char* what) {
    std::cerr << "camera: " << what << "\n";
    return false;
  };
  if (width <= 0 || height <= 0) return fail("width and height must be positive");
  if (!(fx > 0) || !(fy > 0)) return fail("fx and fy must be positive");
  if (!(mm_per_px > 0)) return fail("mm_per_px must be positive");
  if (!(height_mm > 0)) return fail("height_mm must be positive");
  if (!std::isfinite(cx) || !std::isfinite(cy)) return fail("cx and cy must be finite");
  for (double k : {k1, k2, p1, p2, k3}) {
    if (!std::isfinite(k) || std::abs(k) > 10) return fail("distortion coefficients out of range");
  }
  return true;
}

}  // namespace mgps
