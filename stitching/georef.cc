#include "stitching/georef.h"

#include <cmath>
#include <complex>
#include <filesystem>
#include <iomanip>
#include <limits>
#include <map>
#include <sstream>

#include <GeographicLib/LocalCartesian.hpp>
#include <GeographicLib/UTMUPS.hpp>

#include "core/binary_io.h"
#include "core/csv.h"
#include "core/error.h"
#include "core/options.h"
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

bool GeorefStageOptions::Check() const {
  if (capture.empty() || work.empty()) return OptionError("georef: the capture and work folders are required");
  if (points.empty()) return OptionError("georef: the control points file is required");
  return true;
}

GeorefStageSummary RunGeorefStage(const GeorefStageOptions& options, const StageProgress&) {
  if (!options.Check()) throw UsageError("georef: invalid options (see message above)");
  const Capture capture = ReadCapture(options.capture);
  const std::string& work_dir = options.work;
  const std::string& points_path = options.points;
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

void MapPixelToLatLon(const GeoAnchor& anchor, double mm_per_px, double x, double y, double* latitude_deg,
                      double* longitude_deg) {
  const GeographicLib::LocalCartesian local(anchor.latitude_deg, anchor.longitude_deg, anchor.height_m);
  // Map x axis at azimuth az (clockwise from north), map y 90 degrees clockwise from it.
  const double az = anchor.azimuth_deg * M_PI / 180.0;
  const double xm = x * mm_per_px * 1e-3, ym = y * mm_per_px * 1e-3;
  double h = 0;
  local.Reverse(xm * std::sin(az) + ym * std::cos(az), xm * std::cos(az) - ym * std::sin(az), 0.0, *latitude_deg,
                *longitude_deg, h);
}

WorldFile MapWorldFile(const GeoAnchor& anchor, double mm_per_px, double origin_x, double origin_y, int width,
                       int height) {
  if (width < 1 || height < 1) throw UsageError("world file: the raster must have at least one pixel");
  WorldFile w;
  double lat = 0, lon = 0, gamma = 0, k = 0;
  MapPixelToLatLon(anchor, mm_per_px, origin_x, origin_y, &lat, &lon);
  GeographicLib::UTMUPS::Forward(lat, lon, w.zone, w.north, w.c, w.f, gamma, k);
  // The other two corners in the same zone (a map of metres may straddle a zone border).
  auto utm = [&](double col, double row, double* east, double* north) {
    MapPixelToLatLon(anchor, mm_per_px, origin_x + col, origin_y + row, &lat, &lon);
    int zone = 0;
    bool northp = true;
    GeographicLib::UTMUPS::Forward(lat, lon, zone, northp, *east, *north, gamma, k, w.zone);
  };
  double ex = 0, nx = 0, ey = 0, ny = 0;
  utm(width, 0, &ex, &nx);
  utm(0, height, &ey, &ny);
  w.a = (ex - w.c) / width;
  w.d = (nx - w.f) / width;
  w.b = (ey - w.c) / height;
  w.e = (ny - w.f) / height;
  return w;
}

std::string WorldFileText(const WorldFile& w) {
  std::ostringstream t;
  t << std::setprecision(15);
  for (double v : {w.a, w.d, w.b, w.e, w.c, w.f}) t << v << "\n";
  return t.str();
}

std::string UtmPrjText(int zone, bool north) {
  if (zone < 1 || zone > 60) throw UsageError("world file: UTM zone " + std::to_string(zone) + " (polar UPS has no .prj here)");
  std::ostringstream t;
  t << std::setprecision(12) << "PROJCS[\"WGS_1984_UTM_Zone_" << zone << (north ? "N" : "S")
    << "\",GEOGCS[\"GCS_WGS_1984\",DATUM[\"D_WGS_1984\",SPHEROID[\"WGS_1984\",6378137.0,298.257223563]],"
       "PRIMEM[\"Greenwich\",0.0],UNIT[\"Degree\",0.0174532925199433]],PROJECTION[\"Transverse_Mercator\"],"
       "PARAMETER[\"False_Easting\",500000.0],PARAMETER[\"False_Northing\","
    << (north ? "0.0" : "10000000.0") << "],PARAMETER[\"Central_Meridian\"," << (6 * zone - 183)
    << ".0],PARAMETER[\"Scale_Factor\",0.9996],PARAMETER[\"Latitude_Of_Origin\",0.0],UNIT[\"Meter\",1.0]]\n";
  return t.str();
}

WorldFile ReadWorldFile(const std::string& path) {
  if (!fs::exists(path)) throw FileError(path, "no such file");
  std::istringstream in(ReadFileBytes(path));
  double v[6];
  for (int k = 0; k < 6; ++k) {
    std::string token;
    if (!(in >> token)) throw FileError(path, "holds " + std::to_string(k) + " numbers, a world file has six");
    char* end = nullptr;
    v[k] = std::strtod(token.c_str(), &end);
    if (token.empty() || *end || !std::isfinite(v[k])) throw FileError(path, "not a finite number: '" + token + "'");
  }
  std::string extra;
  if (in >> extra) throw FileError(path, "more than six numbers, a world file has six");
  WorldFile w;
  w.a = v[0];
  w.d = v[1];
  w.b = v[2];
  w.e = v[3];
  w.c = v[4];
  w.f = v[5];
  return w;
}

}  // namespace mgps
