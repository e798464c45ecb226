// The small synthetic map the database tests share: a database capture and a test capture of
// one ground, the features stage, and a database built from the truth poses.
#pragma once

#include <string>

#include "database/stages.h"
#include "datasets/feature_stage.h"
#include "simulation/synth.h"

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
  RunFeatureStage(ReadCapture(dir + "/db"), dir + "/work", f);
  BuildDbStageOptions b;
  b.capture = dir + "/db";
  b.work = dir + "/work";
  b.poses = "truth";
  b.db.threads = 2;
  b.check_repeats = check_repeats;
  RunBuildDbStage(b);
}

}  // namespace testing
}  // namespace mgps
