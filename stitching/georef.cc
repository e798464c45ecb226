#include "stitching/georef.h"

#include <cmath>
#include <complex>
#include <filesystem>
#include <iomanip>
#include <limits>
#include <map>
#include <sstream>

#include <GeographicLib/LocalCartesian.hpp>

#include "core/binary_io.h"
#include "core/csv.h"
#include "core/error.h"
#include "datasets/work_dir.h"
#include "stitching/link.h"

namespace mgps {
namespace fs = std::filesystem;
namespace {

using Complex = std::complex<double>;

// Local east / north of each point around the first one.
std::vector<Complex> EastNorth(const std::vector<ControlPoint>& points, const GeographicLib::LocalCartesian& local) {
  std::vector<Complex> out;
  for (const ControlPoint& c : points) {
    double e, n, u;
    local.Forward(c.latitude_deg, c.longitude_deg, c.height_m, e, n, u);
    out.emplace_back(e, n);
  }
  return out;
}

}  // namespace

std::vector<ControlPoint> ReadControlPoints(const std::string& path) {
  const CsvTable table = CsvTable::Read(path, "x_px");
  table.Require({"x_px", "y_px", "latitude_deg", "longitude_deg"}, "control points");
  std::vector<ControlPoint> out;
  for (const CsvRow& row : table.rows()) {
    ControlPoint c;
    c.x_px = row.Coordinate("x_px");
    c.y_px = row.Coordinate("y_px");
    c.latitude_deg = row.Number("latitude_deg");
    c.longitude_deg = row.Number("longitude_deg");
    c.height_m = table.Has("height_m") ? row.Number("height_m") : 0.0;
    if (!(std::abs(c.latitude_deg) <= 90)) throw FileError(row.where(), "latitude_deg must be within +-90");
    if (!(std::abs(c.longitude_deg) <= 180)) throw FileError(row.where(), "longitude_deg must be within +-180");
    if (!(std::abs(c.height_m) < 1e5)) throw FileError(row.where(), "height_m must be finite and below 1e5 m");
    out.push_back(c);
  }
  return out;
}

GeorefFit FitGeoAnchor(const std::vector<ControlPoint>& points, double mm_per_px) {
  if (points.size() < 2) throw UsageError("georef: needs at least 2 control points, got " + std::to_string(points.size()));
  if (!(mm_per_px > 0)) throw UsageError("georef: mm_per_px must be positive");
  const GeographicLib::LocalCartesian local(points[0].latitude_deg, points[0].longitude_deg, points[0].height_m);
  const std::vector<Complex> z = EastNorth(points, local);
  std::vector<Complex> p;
  for (const ControlPoint& c : points) p.emplace_back(c.y_px, c.x_px);  // y + i x
  Complex zm = 0, pm = 0;
  for (size_t k = 0; k < z.size(); ++k) zm += z[k], pm += p[k];
  zm /= static_cast<double>(z.size());
  pm /= static_cast<double>(p.size());
  Complex cross = 0;
  double spread = 0;
  for (size_t k = 0; k < z.size(); ++k) {
    cross += (z[k] - zm) * std::conj(p[k] - pm);
    spread += std::norm(p[k] - pm);
  }
  double farthest = 0;
  for (const Complex& q : p) farthest = std::max(farthest, std::abs(q - p[0]));
  if (farthest < 10) throw UsageError("georef: the control points must lie at least 10 map px apart");
  const double m = mm_per_px * 1e-3;
  const Complex rotation = std::polar(1.0, std::arg(cross));
  const Complex a = m * rotation;
  const Complex b = zm - a * pm;
  GeorefFit fit;
  fit.free_scale_ratio = std::abs(cross) / spread / m;
  double sq = 0;
  for (size_t k = 0; k < z.size(); ++k) {
    const double r = std::abs(a * p[k] + b - z[k]);
    fit.residual_m.push_back(r);
    sq += r * r;
    fit.max_m = std::max(fit.max_m, r);
  }
  fit.rms_m = std::sqrt(sq / static_cast<double>(z.size()));
  double height = 0;
  for (const ControlPoint& c : points) height += c.height_m;
  height /= static_cast<double>(points.size());
  local.Reverse(b.real(), b.imag(), height - points[0].height_m, fit.anchor.latitude_deg, fit.anchor.longitude_deg,
                fit.anchor.height_m);
  double az = -std::arg(rotation) * 180.0 / M_PI;
  az = std::fmod(az, 360.0);
  if (az < 0) az += 360.0;
  if (az >= 360.0) az = 0.0;
  fit.anchor.azimuth_deg = az;
  return fit;
}

GeorefFit RunGeorefStage(const Capture& capture, const std::string& work_dir, const std::string& points_path) {
  const std::string poses = WorkDir(work_dir).Poses();
  if (!fs::exists(poses)) throw FileError(poses, "no such file (run mgps link first: the control points are map pixels)");
  const std::vector<ControlPoint> points = ReadControlPoints(points_path);
  const GeorefFit fit = FitGeoAnchor(points, capture.info.camera.mm_per_px);
  // Marks 5 % off the map's scale are a typo in a coordinate, not a camera error.
  if (std::abs(fit.free_scale_ratio - 1) > 0.05)
    throw FileError(points_path, "the control points lie " + std::to_string(fit.free_scale_ratio) +
                                     " times as far apart as their map pixels at the camera's mm_per_px (" +
                                     std::to_string(capture.info.camera.mm_per_px) + "): a wrong mark?");
  std::ostringstream c;
  c << std::setprecision(4) << "mgps georef: map 0 of " << poses << " from " << points.size() << " control points of "
    << points_path << "; residual RMS " << fit.rms_m << " m, max " << fit.max_m << " m; free-fit scale "
    << fit.free_scale_ratio << " of mm_per_px";
  WriteGeoAnchor(WorkDir(work_dir).GeoAnchor(), fit.anchor,
                 {c.str(), "map x axis at azimuth_deg clockwise from north, map y 90 deg clockwise from it"});
  return fit;
}

}  // namespace mgps
