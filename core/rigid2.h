// 2D rigid and similarity transforms. Names say direction: map_from_frame * point_in_frame
// gives point_in_map. A frame pixel p lands at R(theta) p + t (docs/design.md section 3).
#pragma once

#include <Eigen/Core>

namespace mgps {

// Wraps an angle in radians to (-pi, pi].
double WrapAngle(double radians);

// Rotation then translation: y = R(theta) x + t.
struct Rigid2 {
  double theta = 0.0;                        // radians, counter-clockwise in x-right/y-down axes
  Eigen::Vector2d t = Eigen::Vector2d::Zero();  // translation, in the target frame's units

  Rigid2() = default;
  Rigid2(double theta_in, const Eigen::Vector2d& t_in) : theta(theta_in), t(t_in) {}
  Rigid2(double theta_in, double x, double y) : theta(theta_in), t(x, y) {}

  static Rigid2 Identity() { return Rigid2(); }
  // From a 3x3 [R t; 0 0 1]; the rotation part is projected to the nearest rotation.
  static Rigid2 FromMatrix(const Eigen::Matrix3d& m);

  Eigen::Matrix2d R() const;
  Eigen::Matrix3d ToMatrix() const;
  Rigid2 Inverse() const;
  // (a * b)(p) = a(b(p)): a_from_c = a_from_b * b_from_c.
  Rigid2 operator*(const Rigid2& other) const;
  Eigen::Vector2d operator*(const Eigen::Vector2d& p) const;
};

// Scale, rotation, translation: y = s R(theta) x + t. Used where the camera height changes.
struct Sim2 {
  double scale = 1.0;
  double theta = 0.0;
  Eigen::Vector2d t = Eigen::Vector2d::Zero();

  Sim2() = default;
  Sim2(double scale_in, double theta_in, const Eigen::Vector2d& t_in)
      : scale(scale_in), theta(theta_in), t(t_in) {}
  explicit Sim2(const Rigid2& r) : scale(1.0), theta(r.theta), t(r.t) {}

  Eigen::Matrix3d ToMatrix() const;
  Sim2 Inverse() const;
  Sim2 operator*(const Sim2& other) const;
  Eigen::Vector2d operator*(const Eigen::Vector2d& p) const;
  Rigid2 ToRigid() const { return Rigid2(theta, t); }
};

// The rigid transform that agrees with s at the point p (same image of p, same rotation).
Rigid2 RigidAtPoint(const Sim2& s, const Eigen::Vector2d& p);

// Smallest absolute angle difference |wrap(a - b)| in radians.
double AngleDistance(double a, double b);

}  // namespace mgps
