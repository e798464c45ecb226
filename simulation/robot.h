// A differential-drive robot for the path-following simulation (simulate-path): the true motion,
// the wheel odometry's dead reckoning of it, and a pure-pursuit controller.
//
// Poses are ground_from_robot in ground mm (x right, y down, as the map; theta counter-clockwise
// in those axes, so a positive turn goes from x towards y: to the right on the screen). The
// robot's x axis points forward and its +y side is its right-hand side; the downward camera is
// at the robot's origin with its frame's x axis forward.
#pragma once

#include <cstdint>
#include <random>

#include "core/rigid2.h"
#include "simulation/robot_path.h"

namespace mgps {

// The motion of a robot that drives ds_mm along an arc turning dtheta (robot_before_from_after).
Rigid2 ArcMotion(double ds_mm, double dtheta);

// How far each wheel rolled during one step, mm.
struct WheelTravel {
  double left_mm = 0;
  double right_mm = 0;
};

struct DifferentialDriveOptions {
  // Distance between the wheels' contact points, mm.
  double wheel_base_mm = 300.0;
  // Wheel slip: each wheel's true travel differs from the commanded one by this relative std per
  // step (what no encoder sees).
  double slip_noise = 0.002;

  bool Check() const;
};

// The true robot: commanded speeds in, true motion out.
class DifferentialDrive {
 public:
  DifferentialDrive(const DifferentialDriveOptions& options, const Rigid2& ground_from_robot, uint64_t seed);
  // Drives for dt_s at forward speed v_mm_s and turn rate omega (rad/s, positive towards +y);
  // returns how far the wheels really rolled.
  WheelTravel Step(double v_mm_s, double omega, double dt_s);
  const Rigid2& ground_from_robot() const { return pose_; }

 private:
  DifferentialDriveOptions options_;
  Rigid2 pose_;
  std::mt19937_64 rng_;
};

struct WheelOdometryOptions {
  // Scale error of each wheel's encoder (a wrong wheel radius): it reads (1 + error) times the
  // true travel. 1-3 % of distance is typical; the difference between the two makes the
  // heading drift by (left - right) error * distance / wheel base.
  double left_scale_error = 0.02;
  double right_scale_error = 0.015;
  // Heading bias, rad per metre driven (a wheel-base error, a gyro bias).
  double heading_bias_rad_per_m = 0.002;
  // Encoder noise: each wheel's reading differs from (1 + error) times its true travel by this
  // relative std per step.
  double noise = 0.005;

  bool Check() const;
};

// Dead reckoning from the wheel encoders.
class WheelOdometry {
 public:
  // wheel_base_mm: what the odometry believes it is (the true one: its errors are in options).
  WheelOdometry(const WheelOdometryOptions& options, double wheel_base_mm, const Rigid2& ground_from_robot,
                uint64_t seed);
  // Reads the encoders for one step of true wheel travel and integrates; returns the measured
  // motion (robot_before_from_after).
  Rigid2 Integrate(const WheelTravel& truth);
  // The dead-reckoned pose.
  const Rigid2& ground_from_robot() const { return pose_; }

 private:
  WheelOdometryOptions options_;
  double wheel_base_mm_;
  Rigid2 pose_;
  std::mt19937_64 rng_;
};

struct PurePursuitOptions {
  // Look-ahead along the path from the closest point, mm (Coulter 1992: the goal point). Longer
  // is smoother and cuts corners more.
  double lookahead_mm = 60.0;
  // Forward speed, mm/s.
  double speed_mm_s = 500.0;
  // Largest turn rate, rad/s.
  double max_turn_rate = 8.0;
  // Arc length searched for the closest point around the last progress, mm behind and ahead
  // (so that a path crossing itself is followed, not short-cut).
  double search_back_mm = 50.0;
  double search_ahead_mm = 300.0;

  bool Check() const;
};

// A speed and turn rate to drive.
struct DriveCommand {
  double v_mm_s = 0;
  double omega = 0;
};

// Pure pursuit (Coulter 1992): drive the arc through the point lookahead_mm further along the
// path than the closest one, from the pose the robot believes it has.
class PurePursuit {
 public:
  // Keeps a reference to the path, which must outlive the controller.
  PurePursuit(const RobotPath& path, const PurePursuitOptions& options);
  // The command for the estimated pose; advances the progress along the path.
  DriveCommand Steer(const Rigid2& ground_from_robot);
  // The estimated pose has reached the end of the path.
  bool finished() const { return finished_; }
  // Arc length of the closest point at the last Steer, mm.
  double progress_mm() const { return progress_; }

 private:
  const RobotPath& path_;
  PurePursuitOptions options_;
  double progress_ = 0;
  bool finished_ = false;
};

}  // namespace mgps
