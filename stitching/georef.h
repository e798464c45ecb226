// Georeferencing a map from ground control points: marks on the ground whose map pixel position
// (in poses.csv's map 0) and latitude / longitude the user knows.
//
// The map is a rigid copy of the ground at mm_per_px, so with map point p = (x, y) px and its
// local east / north (e, n) metres around the anchor (GeographicLib LocalCartesian), the
// convention of `locate` (map x axis at azimuth az clockwise from north, map y axis 90 degrees
// clockwise from it) is e + i n = m e^{-i az} (y + i x) + (e0 + i n0), m = mm_per_px / 1000. The fit
// finds az and (e0, n0) by least squares with the scale fixed (rigid Procrustes in the complex
// plane); the anchor is the latitude / longitude of map pixel (0, 0). The scale a free fit would
// give is reported as a check of the camera's mm_per_px.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "core/progress.h"
#include "datasets/capture.h"
#include "datasets/geo_anchor.h"

namespace mgps {

struct ControlPoint {
  double x_px = 0, y_px = 0;
  double latitude_deg = 0, longitude_deg = 0;
  double height_m = 0;
};

// CSV with columns x_px, y_px, latitude_deg, longitude_deg and optionally height_m (by name).
// Throws FileError("FILE:LINE", ...) for a missing column, a non-finite or out-of-range value.
std::vector<ControlPoint> ReadControlPoints(const std::string& path);

struct GeorefFit {
  GeoAnchor anchor;
  // Distance between each point's given and fitted position, metres.
  std::vector<double> residual_m;
  double rms_m = 0, max_m = 0;
  // Metres per map pixel of a fit with a free scale, over mm_per_px / 1000.
  double free_scale_ratio = 1.0;
};

// Needs >= 2 points at least 10 map pixels apart (throws UsageError otherwise).
GeorefFit FitGeoAnchor(const std::vector<ControlPoint>& points, double mm_per_px);

struct GeorefStageOptions {
  // The capture folder (its camera's mm_per_px) and its work folder (poses.csv read,
  // geo_anchor.txt written).
  std::string capture;
  std::string work;
  // The control points CSV (ReadControlPoints).
  std::string points;

  bool Check() const;
};

// The stage's summary is the fit.
using GeorefStageSummary = GeorefFit;

// The stage: fits the points against map 0 of WORK/poses.csv's pixel frame, writes
// WORK/geo_anchor.txt (it reports no progress). Throws FileError naming the points file when a
// free fit's scale is more than 5 % off the camera's mm_per_px (a typo in a coordinate).
GeorefStageSummary RunGeorefStage(const GeorefStageOptions& options, const StageProgress& progress = {});

// Latitude / longitude (degrees) of map pixel (x, y) under an anchor, as `mgps locate` gives them.
void MapPixelToLatLon(const GeoAnchor& anchor, double mm_per_px, double x, double y, double* latitude_deg,
                      double* longitude_deg);

// An Esri world file: easting = a * col + b * row + c, northing = d * col + e * row + f (metres of
// UTM zone `zone`, `north` hemisphere) for the centre of raster pixel (col, row), 0-based. The
// file holds a, d, b, e, c, f, one a line. OpenImageIO's TIFF writer keeps no GeoTIFF tags
// (ModelPixelScale, ModelTiepoint, GeoKeyDirectory: it writes a fixed list of TIFF tags), so the
// mosaic's georeference goes into mosaic.tfw and its coordinate system into mosaic.prj.
struct WorldFile {
  double a = 1, d = 0, b = 0, e = -1, c = 0, f = 0;
  int zone = 0;
  bool north = true;
};

// The world file of a raster whose pixel (col, row) shows map pixel (origin_x + col, origin_y +
// row): the UTM zone of the anchor, the affine through the UTM positions of raster pixels (0, 0),
// (width, 0) and (0, height) (UTM is conformal: over a map of metres the affine is exact to well
// under a millimetre).
WorldFile MapWorldFile(const GeoAnchor& anchor, double mm_per_px, double origin_x, double origin_y, int width,
                       int height);
// The six lines of the file (15 significant digits).
std::string WorldFileText(const WorldFile& w);
// The coordinate system as an Esri .prj (WKT 1 of "WGS 84 / UTM zone Z N|S").
std::string UtmPrjText(int zone, bool north);
// Reads the six numbers of a world file (zone and hemisphere are not in it: left 0 / true).
// Throws FileError naming the file for a missing file or anything but six finite numbers.
WorldFile ReadWorldFile(const std::string& path);

}  // namespace mgps
