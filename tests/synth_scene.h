// Small synthetic scenes for the tests: the generator's options of one, and its ground truth as
// a pose table (the map poses of a test that does not run the mapping stages).
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <utility>
#include <vector>

#include <gtest/gtest.h>

#include "datasets/pose_table.h"
#include "simulation/synth.h"
#include "tests/test_util.h"

namespace mgps::testing {

// `texture` ground of area_width_m x area_height_m metres seen in width x height frames (at the
// generator's default 0.16 mm per pixel), `seed`, 2 threads; everything else the defaults.
inline SynthOptions SceneOptions(const std::string& texture, int width, int height, double area_width_m,
                                 double area_height_m, uint64_t seed) {
  SynthOptions o;
  o.texture = texture;
  o.width = width;
  o.height = height;
  o.area_width_m = area_width_m;
  o.area_height_m = area_height_m;
  o.seed = seed;
  o.threads = 2;
  return o;
}

// A TempDirTest whose folder holds a capture of `scene` at DIR/cap, generated before each test
// and read back into capture_; a capture of fewer than min_frames frames fails the test.
class SceneCaptureTest : public TempDirTest {
 protected:
  SceneCaptureTest(SynthOptions scene, size_t min_frames) : scene_(std::move(scene)), min_frames_(min_frames) {}
  void SetUp() override {
    TempDirTest::SetUp();
    GenerateCapture(scene_, Path("cap"));
    capture_ = ReadCapture(Path("cap"));
    ASSERT_GE(capture_.frames.size(), min_frames_);
  }

  Capture capture_;

 private:
  SynthOptions scene_;
  size_t min_frames_;
};

// Writes `capture` (e.g. one with frames cut out) as a capture folder of its own at `dir` (the
// stages read their capture from its folder): its index files, and its frames' images
// hard-linked from the folder it was read from. Returns the capture of the new folder.
inline Capture WriteCaptureCopy(Capture capture, const std::string& dir) {
  namespace fs = std::filesystem;
  fs::remove_all(dir);
  for (const FrameRecord& f : capture.frames) {
    const fs::path to = fs::path(dir) / f.file;
    fs::create_directories(to.parent_path());
    fs::create_hard_link(capture.ImagePath(f), to);
  }
  capture.dir = dir;
  WriteCapture(capture);
  return ReadCapture(dir);
}

// Every frame's truth as a pose table row (component 0).
inline std::vector<FramePose> TruthPoseTable(const Capture& capture) {
  std::vector<FramePose> poses;
  for (const FrameRecord& f : capture.frames) {
    FramePose p;
    p.index = f.index;
    p.map_from_frame = f.truth_map_from_frame;
    p.scale = f.truth_scale;
    poses.push_back(p);
  }
  return poses;
}

}  // namespace mgps::testing
