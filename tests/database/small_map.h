// The small synthetic map the database tests share: a database capture and a test capture of
// one ground, the features stage, and a database built from the truth poses.
#pragma once

#include <filesystem>
#include <string>

#include <unistd.h>

#include <gtest/gtest.h>

#include "database/stages.h"
#include "mapping/feature_stage.h"
#include "simulation/synth.h"
#include "tests/synth_scene.h"
#include "tests/test_util.h"

namespace mgps {
namespace testing {

// Writes DIR/db (session "database"), DIR/test (session "test", o.test as given), DIR/work
// (features) and DIR/work/map.mgpsdb from the truth; 2 threads.
inline void MakeSmallMap(const std::string& dir, SynthOptions o, bool check_repeats = true) {
  o.threads = 2;
  o.session = "database";
  GenerateCapture(o, dir + "/db");
  o.session = "test";
  GenerateCapture(o, dir + "/test");
  // The features stage first, so build-db reuses WORK/features like the pipeline does.
  FeatureStageOptions f;
  f.threads = 2;
  RunFeatureStage(::mgps::testing::InFolders(f, dir + "/db", dir + "/work"));
  BuildDbStageOptions b;
  b.capture = dir + "/db";
  b.work = dir + "/work";
  b.poses = "truth";
  b.db.threads = 2;
  b.check_repeats = check_repeats;
  RunBuildDbStage(b);
}

// A small square map of 320 x 256 frames at the paper's 0.16 mm/px: `texture`, area_m x area_m,
// `seed`, and a test session of test_frames frames.
inline SynthOptions SmallMapOptions(const std::string& texture, double area_m, uint64_t seed, int test_frames) {
  SynthOptions o = SceneOptions(texture, 320, 256, area_m, area_m, seed);
  o.test.frames = test_frames;
  return o;
}

// A suite over one small map (MakeSmallMap) made once in a temporary folder and removed after
// it. Suite says what map: static SynthOptions MapOptions(), static constexpr bool kCheckRepeats
// and static constexpr const char* kName (the folder's prefix).
template <typename Suite>
class SmallMapSuite : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new std::filesystem::path(FreshTempPath(Suite::kName));
    MakeSmallMap(dir_->string(), Suite::MapOptions(), Suite::kCheckRepeats);
  }
  static void TearDownTestSuite() {
    std::filesystem::remove_all(*dir_);
    delete dir_;
    dir_ = nullptr;
  }
  // DIR/name.
  static std::string D(const std::string& name) { return (*dir_ / name).string(); }
  static inline std::filesystem::path* dir_ = nullptr;
};

}  // namespace testing
}  // namespace mgps
