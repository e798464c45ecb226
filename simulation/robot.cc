#include "simulation/robot.h"

#include <algorithm>
#include <cmath>

#include <iostream>
#include <string>

namespace mgps {

namespace {

bool Fail(const char* who, const char* what) {
  std::cerr << who << ": " << what << "\n";
  return false;
}

}  // namespace

Rigid2 ArcMotion(double ds_mm, double dtheta) {
  if (std::abs(dtheta) < 1e-12) return Rigid2(0.0, ds_mm, 0.0);
  const double r = ds_mm / dtheta;
  return Rigid2(dtheta, r * std::sin(dtheta), r * (1 - std::cos(dtheta)));
}

bool DifferentialDriveOptions::Check() const {
  if (!(wheel_base_mm > 0)) return Fail("DifferentialDriveOptions", "wheel_base_mm must be > 0");
  if (!(slip_noise >= 0 && slip_noise < 0.5)) return Fail("DifferentialDriveOptions", "slip_noise must be in [0, 0.5)");
  return true;
}

DifferentialDrive::DifferentialDrive(const DifferentialDriveOptions& options, const Rigid2& ground_from_robot,
                                     uint64_t seed)
    : options_(options), pose_(ground_from_robot), rng_(seed) {}

WheelTravel DifferentialDrive::Step(double v_mm_s, double omega, double dt_s) {
  std::normal_distribution<double> normal(0.0, 1.0);
  const double half = 0.5 * options_.wheel_base_mm;
  WheelTravel w;
  // Both draws always, so that the stream does not depend on the noise being on.
  const double nl = normal(rng_), nr = normal(rng_);
  w.left_mm = (v_mm_s + omega * half) * dt_s * (1 + options_.slip_noise * nl);
  w.right_mm = (v_mm_s - omega * half) * dt_s * (1 + options_.slip_noise * nr);
  pose_ = pose_ * ArcMotion(0.5 * (w.left_mm + w.right_mm), (w.left_mm - w.right_mm) / options_.wheel_base_mm);
  pose_.theta = WrapAngle(pose_.theta);
  return w;
}

bool WheelOdometryOptions::Check() const {
  const char* who = "WheelOdometryOptions";
  if (!(std::abs(left_scale_error) < 0.5) || !(std::abs(right_scale_error) < 0.5)) {
    return Fail(who, "left_scale_error and right_scale_error must be within +-0.5 (e.g. 0.02 = 2 %)");
  }
  if (!std::isfinite(heading_bias_rad_per_m) || std::abs(heading_bias_rad_per_m) > 1.0) {
    return Fail(who, "heading_bias_rad_per_m must be within +-1 rad per metre");
  }
  if (!(noise >= 0 && noise < 0.5)) return Fail(who, "noise must be in [0, 0.5)");
  return true;
}

WheelOdometry::WheelOdometry(const WheelOdometryOptions& options, double wheel_base_mm,
                             const Rigid2& ground_from_robot, uint64_t seed)
    : options_(options), wheel_base_mm_(wheel_base_mm), pose_(ground_from_robot), rng_(seed) {}

Rigid2 WheelOdometry::Integrate(const WheelTravel& truth) {
  std::normal_distribution<double> normal(0.0, 1.0);
  const double nl = normal(rng_), nr = normal(rng_);
  const double left = truth.left_mm * (1 + options_.left_scale_error) + options_.noise * std::abs(truth.left_mm) * nl;
  const double right =
      truth.right_mm * (1 + options_.right_scale_error) + options_.noise * std::abs(truth.right_mm) * nr;
  const double ds = 0.5 * (left + right);
  const double dtheta = (left - right) / wheel_base_mm_ + options_.heading_bias_rad_per_m * std::abs(ds) * 1e-3;
  const Rigid2 step = ArcMotion(ds, dtheta);
  pose_ = pose_ * step;
  pose_.theta = WrapAngle(pose_.theta);
  return step;
}

bool PurePursuitOptions::Check() const {
  const char* who = "PurePursuitOptions";
  if (!(lookahead_mm > 0)) return Fail(who, "lookahead_mm must be > 0");
  if (!(speed_mm_s > 0)) return Fail(who, "speed_mm_s must be > 0");
  if (!(max_turn_rate > 0)) return Fail(who, "max_turn_rate must be > 0");
  if (!(search_back_mm >= 0) || !(search_ahead_mm > 0)) {
    return Fail(who, "search_back_mm must be >= 0 and search_ahead_mm > 0");
  }
  return true;
}

PurePursuit::PurePursuit(const RobotPath& path, const PurePursuitOptions& options)
    : path_(path), options_(options) {}

DriveCommand PurePursuit::Steer(const Rigid2& ground_from_robot) {
  const RobotPath::Projection p = path_.Project(ground_from_robot.t, progress_ - options_.search_back_mm,
                                                progress_ + options_.search_ahead_mm);
  progress_ = p.s_mm;
  const double length = path_.length_mm();
  const Eigen::Vector2d goal_in_robot =
      ground_from_robot.Inverse() * path_.PointAt(progress_ + options_.lookahead_mm);
  if (length - progress_ < 1.0 || (length - progress_ < options_.lookahead_mm && goal_in_robot.x() <= 0)) {
    finished_ = true;
    return DriveCommand();
  }
  // The arc through the goal, tangent to the heading: curvature 2 y / d^2 (y the goal's lateral
  // offset in the robot's axes, d its distance).
  const double d2 = std::max(goal_in_robot.squaredNorm(), 1e-9);
  const double curvature = 2 * goal_in_robot.y() / d2;
  DriveCommand c;
  c.v_mm_s = options_.speed_mm_s;
  c.omega = std::clamp(c.v_mm_s * curvature, -options_.max_turn_rate, options_.max_turn_rate);
  return c;
}

}  // namespace mgps
