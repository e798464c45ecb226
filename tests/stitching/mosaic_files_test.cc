// The mosaic's three files (mosaic.tif, preview.png, mosaic.txt) are replaced one by one: a run
// killed between them leaves a mixed set, which ReadMosaicInfo must detect.
#include <unistd.h>

#include <filesystem>
#include <string>

#include <gtest/gtest.h>

#include "core/binary_io.h"
#include "core/error.h"
#include "datasets/pose_table.h"
#include "simulation/synth.h"
#include "datasets/work_dir.h"
#include "stitching/link.h"
#include "stitching/mosaic.h"
#include "tests/synth_scene.h"

namespace mgps {
namespace {
namespace fs = std::filesystem;

class MosaicFiles : public ::testing::Test {
 protected:
  void SetUp() override {
    root_ = fs::temp_directory_path() / ("mgps_mosaic_files_" + std::to_string(::getpid()));
    fs::remove_all(root_);
    capture_ = GenerateCapture(::mgps::testing::SceneOptions("asphalt", 160, 128, 0.06, 0.05, 7),
                               (root_ / "capture").string());
    // The truth as the map's poses.
    work_ = (root_ / "work").string();
    WritePoseTable(WorkDir(work_).Poses(), ::mgps::testing::TruthPoseTable(capture_));
    options_.threads = 2;
    options_.tile = 64;
    options_.preview_scale = 0.5;
  }
  void TearDown() override { fs::remove_all(root_); }
  std::string M(const std::string& name) const { return (fs::path(work_) / "mosaic" / name).string(); }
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
  fs::path root_;
  Capture capture_;
  std::string work_;
  MosaicOptions options_;
};

TEST_F(MosaicFiles, AMixedSetIsDetected) {
  const MosaicSummary first = RunMosaicStage(capture_, work_, options_);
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
  RunMosaicStage(capture_, work_, options_);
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
  MosaicOptions smaller = options_;
  smaller.preview_scale = 0.25;
  RunMosaicStage(capture_, work_, smaller);
  EXPECT_NO_THROW(ReadMosaicInfo(WorkDir(work_)));
  WriteFileAtomic(M("preview.png"), old_png);
  ExpectMismatch("preview.png");
  // A tif of this run with other bytes after it: its generation matches, its size does not.
  RunMosaicStage(capture_, work_, options_);
  const std::string generation = ReadMosaicInfo(WorkDir(work_)).generation;
  WriteFileAtomic(M("mosaic.tif"), ReadFileBytes(M("mosaic.tif")) + std::string(8, '\0'));
  EXPECT_EQ(MosaicTiffGeneration(M("mosaic.tif")), generation);
  ExpectMismatch("mosaic.tif");
}

TEST_F(MosaicFiles, OutputsNotWrittenByARunAreRemoved) {
  RunMosaicStage(capture_, work_, options_);
  ASSERT_TRUE(fs::exists(M("mosaic.tif")));
  MosaicOptions no_tiff = options_;
  no_tiff.tiff = false;
  no_tiff.preview_scale = 0;
  RunMosaicStage(capture_, work_, no_tiff);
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

}  // namespace
}  // namespace mgps
