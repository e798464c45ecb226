// Loop closure as a job array (scripts/slurm/): the chunks match the first round's candidates, and
// the merge, reusing those matches, writes byte for byte the whole run's loops.pairs for any
// number of chunks; it refuses a chunk file that is missing, damaged, of other settings or
// inputs, or that does not hold exactly its chunk's candidates.
#include <filesystem>
#include <string>

#include <gtest/gtest.h>

#include "core/binary_io.h"
#include "core/error.h"
#include "datasets/work_dir.h"
#include "mapping/feature_stage.h"
#include "mapping/frame_chunks.h"
#include "mapping/loop_closure.h"
#include "mapping/match_stage.h"
#include "simulation/synth.h"
#include "tests/synth_scene.h"
#include "tests/test_util.h"

namespace mgps {
namespace {
namespace fs = std::filesystem;
using ::mgps::testing::ErrorOf;

class LoopChunks : public ::testing::Test {
 protected:
  // One capture with its features and sequential pairs for every test of the suite.
  static void SetUpTestSuite() {
    dir_ = new fs::path(::mgps::testing::FreshTempDir("loop_chunks"));
    // About 30 frames in sweeps, whose sequence falls apart: candidates by overlap (the chunks')
    // and by appearance (the merge's own).
    GenerateCapture(::mgps::testing::SceneOptions("asphalt", 320, 256, 0.16, 0.12, 11), (*dir_ / "cap").string());
    FeatureStageOptions f = ::mgps::testing::InFolders(FeatureStageOptions(), Cap(), Work());
    f.threads = 2;
    RunFeatureStage(f);
    MatchStageOptions m = ::mgps::testing::InFolders(MatchStageOptions(), Cap(), Work());
    m.threads = 2;
    RunMatchStage(m);
  }
  static void TearDownTestSuite() {
    fs::remove_all(*dir_);
    delete dir_;
  }
  static std::string Cap() { return (*dir_ / "cap").string(); }
  static std::string Work() { return (*dir_ / "work").string(); }
  static LoopStageOptions Options() {
    LoopStageOptions o = ::mgps::testing::InFolders(LoopStageOptions(), Cap(), Work());
    o.threads = 2;
    return o;
  }
  static void RunChunks(int k, const LoopStageOptions& base = Options()) {
    for (int c = k - 1; c >= 0; --c) {
      LoopStageOptions chunk = base;
      chunk.threads = 1 + c % 2;
      chunk.frames = {k, c};
      RunLoopStage(chunk);
    }
  }
  static LoopStageOptions Merge(int k, LoopStageOptions o = Options()) {
    o.frames = {k, -1};
    o.merge = true;
    return o;
  }
  static fs::path* dir_;
};
fs::path* LoopChunks::dir_ = nullptr;

TEST_F(LoopChunks, TheOptionsSayChunkOrMerge) {
  ::mgps::testing::ExpectAChunkOrTheMerge(Options());
  const auto run = ::mgps::testing::RunMgps("loops --capture no-capture --work no-work --chunks 2");
  EXPECT_EQ(run.exit_code, 2) << run.output;
  EXPECT_NE(run.output.find("--chunks needs --chunk k"), std::string::npos) << run.output;
}

TEST_F(LoopChunks, ChunksAndMergeWriteTheWholeRunsFile) {
  const WorkDir work(Work());
  const LoopStageSummary whole = RunLoopStage(Options());
  ASSERT_GT(whole.loops.pairs.size(), 0u) << "the capture has no loops to close";
  const std::vector<LoopCandidate> first =
      FirstRoundCandidates(ReadCapture(Cap()), ReadPoseTable(work.InitialPoses()), ReadPairs(work.SequentialPairs()),
                           Options().candidates);
  ASSERT_GT(first.size(), 0u);
  const std::string pairs = ReadFileBytes(work.LoopPairs());
  const std::string text = ReadFileBytes(work.LoopPairs() + ".txt");
  const size_t frames = ReadCapture(Cap()).frames.size();
  // K = 1, a few, and more chunks than frames (most of them empty).
  for (int k : {1, 2, 3, 7, static_cast<int>(frames) + 3}) {
    SCOPED_TRACE(std::to_string(k) + " chunks");
    fs::remove(work.LoopPairs());
    fs::remove(work.LoopPairs() + ".txt");
    size_t matched = 0;
    for (int c = 0; c < k; ++c) {
      LoopStageOptions chunk = Options();
      chunk.threads = 1 + c % 2;
      chunk.frames = {k, c};
      LoopChunkSummary s;
      const LoopStageSummary r = RunLoopStage(chunk, {}, &s);
      matched += r.candidates;
      EXPECT_EQ(s.all_candidates, first.size());
      EXPECT_TRUE(fs::exists(work.LoopChunkPairs(k, c)));
      EXPECT_TRUE(fs::exists(work.LoopChunkPairs(k, c) + ".settings"));
    }
    EXPECT_EQ(matched, first.size()) << "the chunks split the first round's candidates";
    EXPECT_FALSE(fs::exists(work.LoopPairs())) << "a chunk writes only its chunk file";
    const LoopStageSummary merged = RunLoopStage(Merge(k));
    EXPECT_EQ(ReadFileBytes(work.LoopPairs()), pairs);
    EXPECT_EQ(ReadFileBytes(work.LoopPairs() + ".txt"), text);
    EXPECT_EQ(merged.candidates, whole.candidates);
    EXPECT_EQ(merged.rounds, whole.rounds);
    EXPECT_EQ(merged.reused, first.size()) << "the merge matched a candidate a chunk had matched";
    EXPECT_GT(merged.candidates, merged.reused) << "the merge matched none of the later candidates itself";
    EXPECT_EQ(whole.reused, 0u);
  }
}

TEST_F(LoopChunks, TheMergeRefusesAMissingForeignOrDamagedChunk) {
  const WorkDir work(Work());
  // Only this test's chunk files (the suite shares its work folder).
  fs::remove_all(fs::path(work.LoopChunkPairs(2, 0)).parent_path());
  RunChunks(2);
  fs::remove(work.LoopPairs());
  // Three chunks asked, two made.
  const std::string missing = ErrorOf([&] { RunLoopStage(Merge(3)); });
  EXPECT_NE(missing.find(work.LoopChunkPairs(3, 0)), std::string::npos) << missing;
  EXPECT_NE(missing.find("--chunks 3 --chunk 0"), std::string::npos) << missing;
  // Other pair settings than the chunks'.
  LoopStageOptions other = Options();
  other.pair.min_inliers += 1;
  const std::string settings = ErrorOf([&] { RunLoopStage(Merge(2, other)); });
  EXPECT_NE(settings.find(work.LoopChunkPairs(2, 0) + ".settings"), std::string::npos) << settings;
  EXPECT_NE(settings.find("other loops settings"), std::string::npos) << settings;
  // Other candidate settings.
  other = Options();
  other.candidates.max_per_frame += 1;
  EXPECT_NE(ErrorOf([&] { RunLoopStage(Merge(2, other)); }).find("other loops settings"), std::string::npos);
  // Other initial poses than the chunks were made from.
  const std::string poses = ReadFileBytes(work.InitialPoses());
  WriteFileAtomic(work.InitialPoses(), poses + "\n");
  EXPECT_NE(ErrorOf([&] { RunLoopStage(Merge(2)); }).find("initial poses"), std::string::npos);
  WriteFileAtomic(work.InitialPoses(), poses);
  // A chunk file of another chunk in its place: not its chunk's candidates.
  const std::string chunk0 = ReadFileBytes(work.LoopChunkPairs(2, 0));
  const std::string chunk1 = ReadFileBytes(work.LoopChunkPairs(2, 1));
  ASSERT_NE(chunk0, chunk1);
  WriteFileAtomic(work.LoopChunkPairs(2, 1), chunk0);
  const std::string swapped = ErrorOf([&] { RunLoopStage(Merge(2)); });
  EXPECT_NE(swapped.find(work.LoopChunkPairs(2, 1)), std::string::npos) << swapped;
  EXPECT_NE(swapped.find("candidate"), std::string::npos) << swapped;
  // A damaged chunk file is named.
  WriteFileAtomic(work.LoopChunkPairs(2, 1), chunk1.substr(0, 40));
  const std::string damaged = ErrorOf([&] { RunLoopStage(Merge(2)); });
  EXPECT_NE(damaged.find(work.LoopChunkPairs(2, 1)), std::string::npos) << damaged;
  EXPECT_FALSE(fs::exists(work.LoopPairs()));
  // Made again, the merge goes through.
  LoopStageOptions chunk = Options();
  chunk.frames = {2, 1};
  RunLoopStage(chunk);
  EXPECT_NO_THROW(RunLoopStage(Merge(2)));
  EXPECT_TRUE(fs::exists(work.LoopPairs()));
}

}  // namespace
}  // namespace mgps
