// Georeferencing from ground control points: the fit recovers a known anchor, and the control
// point and anchor files refuse bad input.
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>

#include <GeographicLib/LocalCartesian.hpp>
#include <GeographicLib/UTMUPS.hpp>
#include <gtest/gtest.h>

#include "core/error.h"
#include "datasets/geo_anchor.h"
#include "datasets/work_dir.h"
#include "stitching/georef.h"
#include "tests/test_util.h"

namespace mgps {
namespace {
namespace fs = std::filesystem;

// Latitude / longitude of map pixel (x, y) under an anchor, as `mgps locate` computes it.
ControlPoint Mark(const GeoAnchor& a, double mm_per_px, double x, double y) {
  const GeographicLib::LocalCartesian local(a.latitude_deg, a.longitude_deg, a.height_m);
  const double az = a.azimuth_deg * M_PI / 180.0;
  const double xm = x * mm_per_px * 1e-3, ym = y * mm_per_px * 1e-3;
  ControlPoint c;
  c.x_px = x;
  c.y_px = y;
  double h;
  local.Reverse(xm * std::sin(az) + ym * std::cos(az), xm * std::cos(az) - ym * std::sin(az), 0.0, c.latitude_deg,
                c.longitude_deg, h);
  c.height_m = h;
  return c;
}

TEST(FitGeoAnchor, RecoversTheAnchorOfKnownMarks) {
  GeoAnchor truth;
  truth.latitude_deg = 48.137;
  truth.longitude_deg = 11.575;
  truth.height_m = 520;
  truth.azimuth_deg = 37.5;
  const double mm = 0.16;
  const std::vector<ControlPoint> marks = {Mark(truth, mm, 1000, 2000), Mark(truth, mm, 21000, 3000),
                                           Mark(truth, mm, 15000, 18000), Mark(truth, mm, -4000, 9000)};
  const GeorefFit fit = FitGeoAnchor(marks, mm);
  EXPECT_NEAR(fit.anchor.latitude_deg, truth.latitude_deg, 1e-8);  // ~1 mm
  EXPECT_NEAR(fit.anchor.longitude_deg, truth.longitude_deg, 1e-8);
  EXPECT_NEAR(fit.anchor.azimuth_deg, truth.azimuth_deg, 1e-5);
  EXPECT_NEAR(fit.anchor.height_m, truth.height_m, 0.01);
  EXPECT_LT(fit.max_m, 1e-3);
  EXPECT_NEAR(fit.free_scale_ratio, 1.0, 1e-4);
  // Two marks are enough; a wrong mm_per_px shows in the free-fit scale and the residuals.
  EXPECT_NEAR(FitGeoAnchor({marks[0], marks[2]}, mm).anchor.azimuth_deg, truth.azimuth_deg, 1e-5);
  const GeorefFit off = FitGeoAnchor(marks, 0.17);
  EXPECT_NEAR(off.free_scale_ratio, 0.16 / 0.17, 1e-3);
  EXPECT_GT(off.max_m, 0.05);
  // Azimuth wraps to [0, 360).
  truth.azimuth_deg = 350;
  EXPECT_NEAR(FitGeoAnchor({Mark(truth, mm, 0, 0), Mark(truth, mm, 5000, 100)}, mm).anchor.azimuth_deg, 350, 1e-5);
}

TEST(FitGeoAnchor, RefusesTooFewOrCoincidentMarks) {
  GeoAnchor a;
  a.latitude_deg = 10;
  EXPECT_THROW(FitGeoAnchor({Mark(a, 0.16, 5, 5)}, 0.16), UsageError);
  EXPECT_THROW(FitGeoAnchor({Mark(a, 0.16, 5, 5), Mark(a, 0.16, 6, 6)}, 0.16), UsageError);
}

TEST(GeorefFiles, BadControlPointsAndAnchorsAreRefusedNamingTheLine) {
  const fs::path dir = ::mgps::testing::FreshTempDir("georef");
  const std::string points = (dir / "points.csv").string();
  std::ofstream(points) << "latitude_deg,longitude_deg,x_px,y_px\n48.1,11.5,10,20\n48.2,11.6,3000,20\n";
  const std::vector<ControlPoint> read = ReadControlPoints(points);
  ASSERT_EQ(read.size(), 2u);
  EXPECT_EQ(read[1].x_px, 3000);
  EXPECT_EQ(read[1].latitude_deg, 48.2);
  std::ofstream(points) << "x_px,y_px,latitude_deg\n1,2,3\n";
  EXPECT_THROW(ReadControlPoints(points), FileError);
  std::ofstream(points) << "x_px,y_px,latitude_deg,longitude_deg\n1,2,3,4\n1,2,95,4\n";
  try {
    ReadControlPoints(points);
    ADD_FAILURE() << "latitude 95 accepted";
  } catch (const FileError& e) {
    EXPECT_NE(std::string(e.what()).find(":3"), std::string::npos) << e.what();
  }
  GeoAnchor a;
  a.latitude_deg = -33.5;
  a.longitude_deg = 151.25;
  a.height_m = 12;
  a.azimuth_deg = 271.25;
  const std::string work = dir.string();
  EXPECT_FALSE(ReadGeoAnchor(WorkDir(work).GeoAnchor()).has_value());
  WriteGeoAnchor(WorkDir(work).GeoAnchor(), a, {"test"});
  const std::optional<GeoAnchor> b = ReadGeoAnchor(WorkDir(work).GeoAnchor());
  ASSERT_TRUE(b.has_value());
  EXPECT_EQ(b->latitude_deg, a.latitude_deg);
  EXPECT_EQ(b->azimuth_deg, a.azimuth_deg);
  for (const char* bad : {"latitude_deg 1\nlongitude_deg 2\nheight_m 0\n", "latitude_deg 1\nlongitude_deg 2\nheight_m 0\nazimuth_deg 400\n",
                          "latitude_deg nan\nlongitude_deg 2\nheight_m 0\nazimuth_deg 4\n", "latitude_deg 1 2\n"}) {
    std::ofstream(WorkDir(work).GeoAnchor()) << bad;
    EXPECT_THROW(ReadGeoAnchor(WorkDir(work).GeoAnchor()), FileError) << bad;
  }
  fs::remove_all(dir);
}

// Where the world file puts a raster pixel: latitude / longitude through its UTM zone.
void WorldToLatLon(const WorldFile& w, double col, double row, double* lat, double* lon) {
  GeographicLib::UTMUPS::Reverse(w.zone, w.north, w.a * col + w.b * row + w.c, w.d * col + w.e * row + w.f, *lat, *lon);
}

TEST(WorldFile, PutsEveryRasterPixelWhereTheAnchorDoes) {
  for (const double az : {0.0, 37.5, 271.96}) {
    SCOPED_TRACE(az);
    GeoAnchor anchor;
    anchor.latitude_deg = -33.8688;  // a southern zone, to check the hemisphere too
    anchor.longitude_deg = 151.2093;
    anchor.height_m = 40;
    anchor.azimuth_deg = az;
    const double mm = 0.16, x0 = -350, y0 = 1200;
    const int width = 9000, height = 6000;  // 1.4 x 1.0 m
    const WorldFile w = MapWorldFile(anchor, mm, x0, y0, width, height);
    EXPECT_EQ(w.zone, 56);
    EXPECT_FALSE(w.north);
    // A raster pixel is mm_per_px on the ground, turned by the azimuth (and UTM's meridian
    // convergence, about a degree here), scaled by UTM's k (0.9996-1.0004).
    EXPECT_NEAR(std::hypot(w.a, w.d), mm * 1e-3, mm * 1e-3 * 1e-3);
    EXPECT_NEAR(w.a * w.e - w.b * w.d, -std::pow(mm * 1e-3, 2), std::pow(mm * 1e-3, 2) * 2e-3) << "raster y runs to the map's y";
    for (const auto& [col, row] : {std::pair(0.0, 0.0), std::pair(9000.0, 6000.0), std::pair(4500.0, 10.0), std::pair(123.0, 5000.0)}) {
      double lat = 0, lon = 0, want_lat = 0, want_lon = 0;
      WorldToLatLon(w, col, row, &lat, &lon);
      MapPixelToLatLon(anchor, mm, x0 + col, y0 + row, &want_lat, &want_lon);
      // 1e-9 degrees is 0.1 mm.
      EXPECT_NEAR(lat, want_lat, 1e-9) << col << " " << row;
      EXPECT_NEAR(lon, want_lon, 1e-9) << col << " " << row;
    }
  }
}

TEST(WorldFile, ReadsBackAndRefusesAFileThatIsNotOne) {
  const fs::path dir = ::mgps::testing::FreshTempDir("worldfile");
  GeoAnchor anchor;
  anchor.latitude_deg = 48.137;
  anchor.longitude_deg = 11.575;
  const WorldFile w = MapWorldFile(anchor, 0.16, 10, 20, 640, 480);
  EXPECT_EQ(w.zone, 32);
  EXPECT_TRUE(w.north);
  const std::string path = (dir / "m.tfw").string();
  std::ofstream(path) << WorldFileText(w);
  const WorldFile r = ReadWorldFile(path);
  for (const auto& [got, want] : {std::pair(r.a, w.a), std::pair(r.d, w.d), std::pair(r.b, w.b), std::pair(r.e, w.e)})
    EXPECT_NEAR(got, want, 1e-15);
  EXPECT_NEAR(r.c, w.c, 1e-7);
  EXPECT_NEAR(r.f, w.f, 1e-7);
  const std::string prj = UtmPrjText(w.zone, w.north);
  EXPECT_NE(prj.find("UTM_Zone_32N"), std::string::npos);
  EXPECT_NE(prj.find("\"Central_Meridian\",9.0"), std::string::npos);
  EXPECT_NE(UtmPrjText(56, false).find("\"False_Northing\",10000000.0"), std::string::npos);
  for (const std::string bad : {"1\n2\n3\n", "1\n0\n0\n-1\nx\n5\n", "1 0 0 -1 4 5 6", "1 0 0 -1 nan 5"}) {
    std::ofstream(path) << bad;
    EXPECT_THROW(ReadWorldFile(path), FileError) << bad;
  }
  EXPECT_THROW(ReadWorldFile((dir / "missing.tfw").string()), FileError);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace mgps
