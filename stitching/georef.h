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

// The stage: fits the points against map 0 of WORK/poses.csv's pixel frame, writes
// WORK/geo_anchor.txt. Throws FileError naming the points file when a free fit's scale is more
// than 5 % off the camera's mm_per_px (a typo in a coordinate).
GeorefFit RunGeorefStage(const Capture& capture, const std::string& work_dir, const std::string& points_path);

}  // namespace mgps
