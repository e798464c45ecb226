// The features stage's cache: a .feat is skipped only when it is whole and made with the
// stage's settings, so a truncated file is repaired by a rerun and a mixed set (a run with other
// settings that was interrupted) is made right; and one writer at a time per work folder.
#include <unistd.h>

#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "core/binary_io.h"
#include "core/error.h"
#include "core/folder_lock.h"
#include "mapping/feature_stage.h"
#include "simulation/synth.h"
#include "datasets/work_dir.h"
#include "tests/test_util.h"
#include "tests/synth_scene.h"

namespace mgps {
namespace {
namespace fs = std::filesystem;

class FeatureCache : public ::mgps::testing::SceneCaptureTest {
 protected:
  FeatureCache() : SceneCaptureTest(::mgps::testing::SceneOptions("asphalt", 160, 128, 0.05, 0.04, 7), 3) {}
  void SetUp() override {
    SceneCaptureTest::SetUp();
    options_.capture = D("cap");
    options_.work = D("work");
    options_.threads = 2;
  }
  std::string D(const std::string& name) const { return Path(name); }
  std::string Feat(size_t i) const { return WorkDir(D("work")).Features(capture_.frames[i]); }
  FeatureStageOptions options_;
};

TEST_F(FeatureCache, ATruncatedCacheFileIsRepairedByARerun) {
  const FeatureStageSummary first = RunFeatureStage(options_);
  EXPECT_EQ(first.extracted, capture_.frames.size());
  const std::string good = ReadFileBytes(Feat(1));
  // Cut short in place (as a full disk or a copy would leave it), still newer than its image.
  fs::resize_file(Feat(1), good.size() / 2);
  ASSERT_THROW(ReadFeatures(Feat(1)), FileError);
  const FeatureStageSummary second = RunFeatureStage(options_);
  EXPECT_EQ(second.repaired, 1u);
  EXPECT_EQ(second.extracted, 1u);
  EXPECT_EQ(second.skipped, capture_.frames.size() - 1);
  EXPECT_EQ(ReadFileBytes(Feat(1)), good);
  // A third run has nothing to do.
  EXPECT_EQ(RunFeatureStage(options_).extracted, 0u);
}

TEST_F(FeatureCache, TheStageReadsItsFoldersFromItsOptionsAndReportsItsFrames) {
  const ::mgps::testing::RecordingProgress progress;
  const FeatureStageSummary s = RunFeatureStage(options_, progress);
  EXPECT_EQ(s.frames, capture_.frames.size());
  EXPECT_EQ(progress.labels(), std::vector<std::string>{"frames"});
  ASSERT_NE(progress.Find("frames"), nullptr);
  EXPECT_EQ(progress.Find("frames")->done, capture_.frames.size());
  EXPECT_EQ(progress.Find("frames")->total, capture_.frames.size());
  EXPECT_TRUE(fs::exists(Feat(0)));
  // Without its work folder (or capture) the options are refused before any work.
  FeatureStageOptions no_work = options_;
  no_work.work.clear();
  EXPECT_FALSE(no_work.Check());
  EXPECT_THROW(RunFeatureStage(no_work), UsageError);
  FeatureStageOptions no_capture = options_;
  no_capture.capture.clear();
  EXPECT_THROW(RunFeatureStage(no_capture), UsageError);
}

TEST_F(FeatureCache, AMixedSetIsMadeRight) {
  RunFeatureStage(options_);
  const std::string settings = ReadFileBytes(WorkDir(D("work")).FeatureSettings());
  const std::string good = ReadFileBytes(Feat(2));
  // An interrupted run with other settings rewrote frame 2 (and not settings.txt): its file is
  // whole and newer than the image, but tagged with the other settings.
  FeatureStageOptions other = options_;
  other.sift.contrast_threshold = 0.02;
  const FeatureSet f = ExtractFrameFeatures(capture_.ImagePath(capture_.frames[2]), capture_.info.camera, other.sift);
  WriteFeatures(Feat(2), f, FeatureSettingsTag(FeatureSettingsText(other.sift, capture_.info.camera)));
  EXPECT_EQ(ReadFileBytes(WorkDir(D("work")).FeatureSettings()), settings);
  const FeatureStageSummary s = RunFeatureStage(options_);
  EXPECT_EQ(s.repaired, 1u);
  EXPECT_EQ(ReadFileBytes(Feat(2)), good);
  // A file of an older mgps (no tag) is made again too, once.
  WriteFeatures(Feat(0), ReadFeatures(Feat(0)), 0);
  EXPECT_EQ(RunFeatureStage(options_).repaired, 1u);
  EXPECT_EQ(RunFeatureStage(options_).repaired, 0u);
}

TEST_F(FeatureCache, ASecondWriterIsRefusedAtOnce) {
  const FolderLock other((fs::path(D("work")) / "features").string(), FolderLock::Mode::kExclusive, "features");
  try {
    RunFeatureStage(options_);
    FAIL() << "two writers in one work folder";
  } catch (const FileError& e) {
    EXPECT_NE(std::string(e.what()).find("in use by another mgps process"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find(D("work")), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(Feat(0)));
  // Through the program: exit 1 and the folder named.
  const ::mgps::testing::RunResult r =
      ::mgps::testing::RunMgps("features --quiet --capture " + D("cap") + " --work " + D("work"));
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_NE(r.output.find("in use by another mgps process (the last to write it: mgps features, pid " +
                          std::to_string(::getpid()) + ")"),
            std::string::npos)
      << r.output;
}

}  // namespace
}  // namespace mgps
