// The mosaic's three files (mosaic.tif, preview.png, mosaic.txt) are replaced one by one: a run
// killed between them leaves a mixed set, which ReadMosaicInfo must detect.
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <string>

#include <GeographicLib/UTMUPS.hpp>
#include <gtest/gtest.h>

#include "core/binary_io.h"
#include "core/error.h"
#include "datasets/geo_anchor.h"
#include "datasets/pose_table.h"
#include "simulation/synth.h"
#include "datasets/work_dir.h"
#include "stitching/georef.h"
#include "stitching/link.h"
#include "stitching/mosaic.h"
#include "tests/stitching/mosaic_scene.h"
#include "tests/synth_scene.h"
#include "tests/test_util.h"

namespace mgps {
namespace {
namespace fs = std::filesystem;

class MosaicFiles : public ::mgps::testing::MosaicScene {
 protected:
  // Expects ReadMosaicInfo to refuse the folder with a message naming `file`.
  void ExpectMismatch(const std::string& file) const {
    SCOPED_TRACE(file);
    try {
      ReadMosaicInfo(WorkDir(work_));
      ADD_FAILURE() << "a mixed mosaic set was accepted";
    } catch (const FileError& e) {
      EXPECT_NE(std::string(e.what()).find(file), std::string::npos) << e.what();
    }
  }
};

TEST_F(MosaicFiles, AMixedSetIsDetected) {
  const MosaicStageSummary first = RunMosaicStage(options_);
  const MosaicInfo a = ReadMosaicInfo(WorkDir(work_));
  EXPECT_EQ(a.generation.size(), 16u);
  EXPECT_TRUE(a.has_tiff);
  EXPECT_TRUE(a.has_preview);
  EXPECT_EQ(a.width, first.width);
  EXPECT_EQ(a.levels, first.levels);
  EXPECT_EQ(MosaicTiffGeneration(M("mosaic.tif")), a.generation);
  const std::string old_txt = ReadFileBytes(M("mosaic.txt")), old_tif = ReadFileBytes(M("mosaic.tif"));
  const std::string old_png = ReadFileBytes(M("preview.png"));

  // The same map again: another generation, even though the pictures are the same.
  RunMosaicStage(options_);
  const MosaicInfo b = ReadMosaicInfo(WorkDir(work_));
  EXPECT_NE(b.generation, a.generation);
  const std::string new_txt = ReadFileBytes(M("mosaic.txt"));

  // Killed after the new mosaic.tif, before the new mosaic.txt: the old txt beside a new tif.
  WriteFileAtomic(M("mosaic.txt"), old_txt);
  ExpectMismatch("mosaic.tif");
  // The other way round: a new txt beside the old tif.
  WriteFileAtomic(M("mosaic.txt"), new_txt);
  WriteFileAtomic(M("mosaic.tif"), old_tif);
  ExpectMismatch("mosaic.tif");
  // The old preview beside the new txt of a run with another preview scale (a preview of the
  // same content would pass: it is checked by its bytes).
  MosaicStageOptions smaller = options_;
  smaller.mosaic.preview.scale = 0.25;
  RunMosaicStage(smaller);
  EXPECT_NO_THROW(ReadMosaicInfo(WorkDir(work_)));
  WriteFileAtomic(M("preview.png"), old_png);
  ExpectMismatch("preview.png");
  // A tif of this run with other bytes after it: its generation matches, its size does not.
  RunMosaicStage(options_);
  const std::string generation = ReadMosaicInfo(WorkDir(work_)).generation;
  WriteFileAtomic(M("mosaic.tif"), ReadFileBytes(M("mosaic.tif")) + std::string(8, '\0'));
  EXPECT_EQ(MosaicTiffGeneration(M("mosaic.tif")), generation);
  ExpectMismatch("mosaic.tif");
}

TEST_F(MosaicFiles, OutputsNotWrittenByARunAreRemoved) {
  RunMosaicStage(options_);
  ASSERT_TRUE(fs::exists(M("mosaic.tif")));
  MosaicStageOptions no_tiff = options_;
  no_tiff.mosaic.tiff = false;
  no_tiff.mosaic.preview.scale = 0;
  RunMosaicStage(no_tiff);
  EXPECT_FALSE(fs::exists(M("mosaic.tif")));
  EXPECT_FALSE(fs::exists(M("preview.png")));
  const MosaicInfo info = ReadMosaicInfo(WorkDir(work_));
  EXPECT_FALSE(info.has_tiff);
  EXPECT_FALSE(info.has_preview);
  // A mosaic.txt of an mgps before generations is refused, not trusted.
  WriteFileAtomic(M("mosaic.txt"), "origin_x 0\norigin_y 0\nwidth 10\nheight 10\nlevels 1\ntile 64\nframes 1\n"
                                   "preview_scale 0\nmm_per_px 0.16\n");
  ExpectMismatch("generation");
}

// With a geo anchor the TIFF gets a world file and a .prj beside it, tied to the run like the
// other files; without one neither stays.
TEST_F(MosaicFiles, AGeoAnchorGivesAWorldFileThatReadsBack) {
  GeoAnchor anchor;
  anchor.latitude_deg = 48.137;
  anchor.longitude_deg = 11.575;
  anchor.azimuth_deg = 90;  // map x east, map y south
  WriteGeoAnchor(WorkDir(work_).GeoAnchor(), anchor, {"test"});
  const MosaicStageSummary s = RunMosaicStage(options_);
  EXPECT_EQ(s.utm_zone, "32N");
  const MosaicInfo info = ReadMosaicInfo(WorkDir(work_));
  ASSERT_TRUE(info.has_world_file);
  EXPECT_EQ(info.utm_zone, "32N");
  const WorldFile w = ReadWorldFile(M("mosaic.tfw"));
  // Azimuth 90: raster x runs east, raster y south, each pixel mm_per_px; UTM's grid north is
  // turned from true north by the meridian convergence (1.9 degrees at 11.575 E in zone 32).
  const double m = capture_.info.camera.mm_per_px * 1e-3;
  int zone = 0;
  bool north = true;
  double e = 0, n = 0, gamma = 0, k = 0;
  GeographicLib::UTMUPS::Forward(anchor.latitude_deg, anchor.longitude_deg, zone, north, e, n, gamma, k);
  EXPECT_NEAR(std::hypot(w.a, w.d), m * k, m * 1e-4);
  EXPECT_NEAR(std::hypot(w.b, w.e), m * k, m * 1e-4);
  EXPECT_NEAR(std::abs(std::atan2(w.d, w.a)) * 180 / M_PI, std::abs(gamma), 0.01);
  EXPECT_GT(w.a, 0.99 * m);
  EXPECT_LT(w.e, -0.99 * m);
  // Pixel (0, 0) is map pixel (origin_x, origin_y).
  double lat = 0, lon = 0, want_lat = 0, want_lon = 0;
  GeographicLib::UTMUPS::Reverse(32, true, w.c, w.f, lat, lon);
  MapPixelToLatLon(anchor, capture_.info.camera.mm_per_px, info.origin_x, info.origin_y, &want_lat, &want_lon);
  EXPECT_NEAR(lat, want_lat, 1e-9);
  EXPECT_NEAR(lon, want_lon, 1e-9);
  EXPECT_NE(ReadFileBytes(M("mosaic.prj")).find("UTM_Zone_32N"), std::string::npos);
  // A world file of another run is detected.
  WriteFileAtomic(M("mosaic.tfw"), WorldFileText(MapWorldFile(anchor, 0.16, 0, 0, 10, 10)));
  ExpectMismatch("mosaic.tfw");
  // Without the anchor, neither file stays.
  fs::remove(WorkDir(work_).GeoAnchor());
  EXPECT_TRUE(RunMosaicStage(options_).utm_zone.empty());
  EXPECT_FALSE(fs::exists(M("mosaic.tfw")));
  EXPECT_FALSE(fs::exists(M("mosaic.prj")));
  EXPECT_FALSE(ReadMosaicInfo(WorkDir(work_)).has_world_file);
}

}  // namespace
}  // namespace mgps
