// The path a simulated robot follows (simulate-path): a polyline on the ground, in ground mm (the
// synthetic ground's axes: x right, y down, as the map's), with its arc length. Made from a CSV
// of waypoints or generated (a figure-eight, a lawn-mower pattern) of a given length.
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>

namespace mgps {

class RobotPath {
 public:
  // Where a point lies relative to the path: the arc length of its closest point and its signed
  // distance from the path (the cross-track error), mm, positive on the path's +y side (to the
  // right of the direction of travel, with y down).
  struct Projection {
    double s_mm = 0;
    double offset_mm = 0;
  };

  RobotPath() = default;
  // Through the points in order; consecutive repeats are dropped. Throws std::invalid_argument
  // when fewer than two distinct points remain.
  explicit RobotPath(std::vector<Eigen::Vector2d> points_mm);

  // Two tangent circles of the given radius traced in turn (centres 2 radius apart along x, the
  // crossing at the tangent point, the left circle counter-clockwise and the right one clockwise
  // in x-right/y-down axes) until length_mm, sampled every step_mm; starts at the crossing.
  static RobotPath FigureEight(double radius_mm, double length_mm, double step_mm = 5.0);
  // Rows along x of row_length_mm, spacing_mm apart in y, joined by half circles, until
  // length_mm, sampled every step_mm.
  static RobotPath LawnMower(double row_length_mm, double spacing_mm, double length_mm,
                             double step_mm = 5.0);
  // A CSV with columns x_mm,y_mm (one waypoint a row, a header line naming them). Throws
  // FileError naming the file (and line) for a missing file, a missing column, a bad number or
  // fewer than two distinct waypoints.
  static RobotPath ReadCsv(const std::string& path);

  // The same path moved by offset_mm.
  RobotPath Shifted(const Eigen::Vector2d& offset_mm) const;

  double length_mm() const { return s_.empty() ? 0.0 : s_.back(); }
  const std::vector<Eigen::Vector2d>& points() const { return points_; }
  // The point at arc length s (clamped to [0, length]).
  Eigen::Vector2d PointAt(double s_mm) const;
  // Unit direction of travel at arc length s.
  Eigen::Vector2d DirectionAt(double s_mm) const;
  // The closest point among the segments within [s_lo, s_hi] of arc length (a window around the
  // last known progress, so that the crossing of a figure-eight or the next row of a lawn-mower
  // is not taken for the path being followed). Before the start and past the end the path goes
  // on straight (the offset stays lateral); s_mm is clamped to [0, length].
  Projection Project(const Eigen::Vector2d& point_mm, double s_lo, double s_hi) const;
  // Lowest and highest corner of the points' bounding box.
  void Bounds(Eigen::Vector2d* lo, Eigen::Vector2d* hi) const;

 private:
  size_t SegmentAt(double s_mm) const;

  std::vector<Eigen::Vector2d> points_;
  // Arc length at each point.
  std::vector<double> s_;
};

}  // namespace mgps
