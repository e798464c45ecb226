#include "core/rigid2.h"

#include <cmath>

#include <Eigen/Geometry>

namespace mgps {

double WrapAngle(double radians) {
  double a = std::fmod(radians + M_PI, 2.0 * M_PI);
  if (a < 0) a += 2.0 * M_PI;
  a -= M_PI;
  return a == -M_PI ? M_PI : a;
}

double AngleDistance(double a, double b) { return std::abs(WrapAngle(a - b)); }

Rigid2 Rigid2::FromMatrix(const Eigen::Matrix3d& m) {
  // atan2 of the averaged rotation entries is the nearest rotation in the Frobenius sense.
  const double theta = std::atan2(m(1, 0) - m(0, 1), m(0, 0) + m(1, 1));
  return Rigid2(theta, Eigen::Vector2d(m(0, 2), m(1, 2)));
}

Eigen::Matrix2d Rigid2::R() const { return Eigen::Rotation2Dd(theta).toRotationMatrix(); }

Eigen::Matrix3d Rigid2::ToMatrix() const {
  Eigen::Matrix3d m = Eigen::Matrix3d::Identity();
  m.topLeftCorner<2, 2>() = R();
  m.topRightCorner<2, 1>() = t;
  return m;
}

Rigid2 Rigid2::Inverse() const { return Rigid2(WrapAngle(-theta), -(R().transpose() * t)); }

Rigid2 Rigid2::operator*(const Rigid2& other) const {
  return Rigid2(WrapAngle(theta + other.theta), R() * other.t + t);
}

Eigen::Vector2d Rigid2::operator*(const Eigen::Vector2d& p) const { return R() * p + t; }

Eigen::Matrix3d Sim2::ToMatrix() const {
  Eigen::Matrix3d m = Eigen::Matrix3d::Identity();
  m.topLeftCorner<2, 2>() = scale * Eigen::Rotation2Dd(theta).toRotationMatrix();
  m.topRightCorner<2, 1>() = t;
  return m;
}

Sim2 Sim2::Inverse() const {
  const Eigen::Matrix2d r_inv = Eigen::Rotation2Dd(-theta).toRotationMatrix();
  return Sim2(1.0 / scale, WrapAngle(-theta), -(r_inv * t) / scale);
}

Sim2 Sim2::operator*(const Sim2& other) const {
  return Sim2(scale * other.scale, WrapAngle(theta + other.theta), (*this) * other.t);
}

Eigen::Vector2d Sim2::operator*(const Eigen::Vector2d& p) const {
  return scale * (Eigen::Rotation2Dd(theta).toRotationMatrix() * p) + t;
}

Rigid2 RigidAtPoint(const Sim2& s, const Eigen::Vector2d& p) {
  Rigid2 r(s.theta, Eigen::Vector2d::Zero());
  r.t = s * p - r.R() * p;
  return r;
}

}  // namespace mgps
