// The scene of the mosaic tests: a small synthetic capture in a fresh folder per test, its truth
// as the map's poses, and mosaic options for it (64 px tiles, a half-scale preview, 2 threads).
#pragma once

#include <filesystem>
#include <string>

#include "datasets/capture.h"
#include "datasets/pose_table.h"
#include "datasets/work_dir.h"
#include "simulation/synth.h"
#include "stitching/mosaic.h"
#include "tests/synth_scene.h"
#include "tests/test_util.h"

namespace mgps::testing {

class MosaicScene : public TempDirTest {
 protected:
  void SetUp() override {
    TempDirTest::SetUp();
    capture_ = GenerateCapture(SceneOptions("asphalt", 160, 128, 0.06, 0.05, 7), (dir_ / "capture").string());
    work_ = (dir_ / "work").string();
    WritePoseTable(WorkDir(work_).Poses(), TruthPoseTable(capture_));
    options_.capture = capture_.dir;
    options_.work = work_;
    options_.mosaic.threads = 2;
    options_.mosaic.tile = 64;
    options_.mosaic.preview.scale = 0.5;
  }
  // WORK/mosaic/name.
  std::string M(const std::string& name) const { return (std::filesystem::path(work_) / "mosaic" / name).string(); }

  Capture capture_;
  std::string work_;
  MosaicStageOptions options_;
};

}  // namespace mgps::testing
