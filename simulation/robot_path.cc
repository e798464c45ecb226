#include "simulation/robot_path.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "core/csv.h"
#include "core/error.h"

namespace mgps {

namespace {

// The first length_mm of a dense polyline (the last point interpolated).
std::vector<Eigen::Vector2d> Cut(const std::vector<Eigen::Vector2d>& dense, double length_mm) {
  std::vector<Eigen::Vector2d> out;
  if (dense.empty()) return out;
  out.push_back(dense[0]);
  double s = 0;
  for (size_t i = 1; i < dense.size(); ++i) {
    const double d = (dense[i] - dense[i - 1]).norm();
    if (s + d >= length_mm) {
      const double f = d > 0 ? (length_mm - s) / d : 0.0;
      out.push_back(dense[i - 1] + f * (dense[i] - dense[i - 1]));
      return out;
    }
    s += d;
    out.push_back(dense[i]);
  }
  return out;
}

}  // namespace

RobotPath::RobotPath(std::vector<Eigen::Vector2d> points_mm) {
  for (const Eigen::Vector2d& p : points_mm) {
    if (!points_.empty() && (p - points_.back()).norm() < 1e-9) continue;
    s_.push_back(points_.empty() ? 0.0 : s_.back() + (p - points_.back()).norm());
    points_.push_back(p);
  }
  if (points_.size() < 2) throw std::invalid_argument("a path needs at least two distinct points");
}

RobotPath RobotPath::FigureEight(double radius_mm, double length_mm, double step_mm) {
  if (!(radius_mm > 0) || !(length_mm > 0) || !(step_mm > 0)) {
    throw std::invalid_argument("figure-eight: radius, length and step must be positive");
  }
  const double circle = 2 * M_PI * radius_mm;
  std::vector<Eigen::Vector2d> dense;
  const int64_t n = static_cast<int64_t>(std::ceil(length_mm / step_mm)) + 1;
  for (int64_t i = 0; i <= n; ++i) {
    const double u = std::fmod(i * step_mm, 2 * circle);
    // Right circle first (centre (R, 0), from its leftmost point, leaving along +y), then the
    // left one (centre (-R, 0)), so that the heading is continuous at the crossing.
    if (u < circle) {
      const double phi = M_PI - u / radius_mm;
      dense.emplace_back(radius_mm + radius_mm * std::cos(phi), radius_mm * std::sin(phi));
    } else {
      const double phi = (u - circle) / radius_mm;
      dense.emplace_back(-radius_mm + radius_mm * std::cos(phi), radius_mm * std::sin(phi));
    }
  }
  return RobotPath(Cut(dense, length_mm));
}

RobotPath RobotPath::LawnMower(double row_length_mm, double spacing_mm, double length_mm, double step_mm) {
  if (!(row_length_mm > 0) || !(spacing_mm > 0) || !(length_mm > 0) || !(step_mm > 0)) {
    throw std::invalid_argument("lawn-mower: row length, spacing, length and step must be positive");
  }
  const double r = 0.5 * spacing_mm;
  std::vector<Eigen::Vector2d> dense;
  double total = 0;
  for (int row = 0; total < length_mm + step_mm; ++row) {
    const double y = row * spacing_mm;
    const bool forward = row % 2 == 0;
    const int n = std::max(1, static_cast<int>(std::ceil(row_length_mm / step_mm)));
    for (int i = 0; i <= n; ++i) {
      const double x = row_length_mm * i / n;
      dense.emplace_back(forward ? x : row_length_mm - x, y);
    }
    // The half circle to the next row, turning towards +y.
    const Eigen::Vector2d centre(forward ? row_length_mm : 0.0, y + r);
    const int m = std::max(2, static_cast<int>(std::ceil(M_PI * r / step_mm)));
    for (int i = 1; i < m; ++i) {
      const double a = forward ? -M_PI / 2 + M_PI * i / m : -M_PI / 2 - M_PI * i / m;
      dense.push_back(centre + r * Eigen::Vector2d(std::cos(a), std::sin(a)));
    }
    total += row_length_mm + M_PI * r;
  }
  return RobotPath(Cut(dense, length_mm));
}

RobotPath RobotPath::ReadCsv(const std::string& path) {
  const CsvTable table = CsvTable::Read(path, "x_mm");
  table.Require({"x_mm", "y_mm"}, "a waypoint file");
  std::vector<Eigen::Vector2d> points;
  for (const CsvRow& row : table.rows()) points.emplace_back(row.Coordinate("x_mm"), row.Coordinate("y_mm"));
  try {
    return RobotPath(points);
  } catch (const std::invalid_argument&) {
    throw FileError(path, "a waypoint file needs at least two distinct waypoints (x_mm,y_mm)");
  }
}

RobotPath RobotPath::Shifted(const Eigen::Vector2d& offset_mm) const {
  std::vector<Eigen::Vector2d> moved = points_;
  for (Eigen::Vector2d& p : moved) p += offset_mm;
  return RobotPath(moved);
}

size_t RobotPath::SegmentAt(double s_mm) const {
  const auto it = std::upper_bound(s_.begin(), s_.end(), s_mm);
  const size_t i = it == s_.begin() ? 0 : static_cast<size_t>(it - s_.begin()) - 1;
  return std::min(i, points_.size() - 2);
}

Eigen::Vector2d RobotPath::PointAt(double s_mm) const {
  s_mm = std::clamp(s_mm, 0.0, length_mm());
  const size_t i = SegmentAt(s_mm);
  const double d = s_[i + 1] - s_[i];
  const double f = d > 0 ? (s_mm - s_[i]) / d : 0.0;
  return points_[i] + f * (points_[i + 1] - points_[i]);
}

Eigen::Vector2d RobotPath::DirectionAt(double s_mm) const {
  const size_t i = SegmentAt(std::clamp(s_mm, 0.0, length_mm()));
  return (points_[i + 1] - points_[i]).normalized();
}

RobotPath::Projection RobotPath::Project(const Eigen::Vector2d& point_mm, double s_lo, double s_hi) const {
  const size_t first = SegmentAt(std::max(0.0, s_lo));
  const size_t last = SegmentAt(std::min(length_mm(), s_hi));
  Projection best;
  double best_d2 = std::numeric_limits<double>::infinity();
  for (size_t i = first; i <= last; ++i) {
    const Eigen::Vector2d a = points_[i], ab = points_[i + 1] - points_[i];
    const double len2 = ab.squaredNorm();
    // The first and last segments go on as rays, so that a robot past an end has a lateral
    // error, not its distance from the end point.
    const double lo = i == 0 ? -std::numeric_limits<double>::infinity() : 0.0;
    const double hi = i + 2 == points_.size() ? std::numeric_limits<double>::infinity() : 1.0;
    const double f = len2 > 0 ? std::clamp((point_mm - a).dot(ab) / len2, lo, hi) : 0.0;
    const Eigen::Vector2d q = a + f * ab;
    const double d2 = (point_mm - q).squaredNorm();
    if (d2 < best_d2) {
      best_d2 = d2;
      best.s_mm = std::clamp(s_[i] + f * std::sqrt(len2), 0.0, length_mm());
      // The direction of travel turned by +90 degrees (towards +y): the right-hand side.
      const Eigen::Vector2d normal(-ab.y(), ab.x());
      const double side = (point_mm - q).dot(normal);
      best.offset_mm = (side < 0 ? -1.0 : 1.0) * std::sqrt(d2);
    }
  }
  return best;
}

void RobotPath::Bounds(Eigen::Vector2d* lo, Eigen::Vector2d* hi) const {
  *lo = *hi = points_.front();
  for (const Eigen::Vector2d& p : points_) {
    *lo = lo->cwiseMin(p);
    *hi = hi->cwiseMax(p);
  }
}

}  // namespace mgps
