// Chunks of frames (the tasks of a job array, scripts/slurm/): every frame in exactly one chunk;
// features and match run chunk by chunk, in any order and side by side, give byte for byte the
// files of the whole-capture run; the merge refuses a missing chunk or one of other settings.
#include <filesystem>
#include <set>

#include <gtest/gtest.h>

#include "core/binary_io.h"
#include "core/error.h"
#include "core/folder_lock.h"
#include "datasets/work_dir.h"
#include "mapping/feature_stage.h"
#include "mapping/frame_chunks.h"
#include "mapping/match_stage.h"
#include "simulation/synth.h"
#include "tests/synth_scene.h"
#include "tests/test_util.h"

namespace mgps {
namespace {
namespace fs = std::filesystem;
using ::mgps::testing::ErrorOf;

TEST(FrameChunks, EveryFrameLiesInExactlyOneChunk) {
  for (size_t n : {0u, 1u, 5u, 17u, 100u, 400000u}) {
    for (int k : {1, 2, 3, 7, 64, 200}) {
      size_t next = 0, smallest = n + 1, largest = 0;
      for (int c = 0; c < k; ++c) {
        const FrameChunk chunk = ChunkOfFrames(n, k, c);
        EXPECT_EQ(chunk.begin, next) << n << " frames, chunk " << c << " of " << k;
        EXPECT_LE(chunk.begin, chunk.end);
        next = chunk.end;
        smallest = std::min(smallest, chunk.size());
        largest = std::max(largest, chunk.size());
      }
      EXPECT_EQ(next, n) << n << " frames in " << k << " chunks";
      EXPECT_LE(largest - smallest, 1u) << n << " frames in " << k << " chunks";
    }
  }
  EXPECT_EQ(ChunkName(8, 3), "3-of-8");
}

TEST(FrameChunks, ASelectionOutOfRangeIsRefused) {
  EXPECT_TRUE((ChunkSelection{0, -1}).Check("features"));
  EXPECT_TRUE((ChunkSelection{4, 3}).Check("features"));
  EXPECT_TRUE((ChunkSelection{4, -1}).Check("match"));  // the merge
  EXPECT_FALSE((ChunkSelection{4, 4}).Check("features"));
  EXPECT_FALSE((ChunkSelection{0, 0}).Check("features"));
  EXPECT_FALSE((ChunkSelection{-1, -1}).Check("features"));
  // The folders given, so that only the selection decides.
  const FeatureStageOptions f = ::mgps::testing::InFolders(FeatureStageOptions(), "cap", "work");
  EXPECT_TRUE(f.Check());
  FeatureStageOptions chunked = f;
  chunked.frames = {4, -1};
  EXPECT_FALSE(chunked.Check());  // features has no merge
  ::mgps::testing::ExpectAChunkOrTheMerge(::mgps::testing::InFolders(MatchStageOptions(), "cap", "work"));
}

TEST(FrameChunks, TheProgramRefusesAChunkOutOfRangeOrNoChunkAtAll) {
  using ::mgps::testing::RunMgps;
  const auto f = RunMgps("features --capture no-capture --work no-work --chunks 2 --chunk 2");
  EXPECT_EQ(f.exit_code, 2) << f.output;
  EXPECT_NE(f.output.find("features: chunk must be in 0..1"), std::string::npos) << f.output;
  const auto m = RunMgps("match --capture no-capture --work no-work --chunks 2");
  EXPECT_EQ(m.exit_code, 2) << m.output;
  EXPECT_NE(m.output.find("--chunks needs --chunk k (match one chunk) or --merge"), std::string::npos) << m.output;
  const auto help = RunMgps("match --help");
  EXPECT_NE(help.output.find("--merge"), std::string::npos);
}

class ChunkedStages : public ::mgps::testing::SceneCaptureTest {
 protected:
  ChunkedStages() : SceneCaptureTest(::mgps::testing::SceneOptions("asphalt", 160, 128, 0.07, 0.05, 5), 8) {}
  std::string D(const std::string& name) const { return Path(name); }
  // Options of a stage over the capture, into work folder D(work).
  template <typename Options>
  Options At(const std::string& work) const {
    return ::mgps::testing::InFolders(Options(), capture_.dir, D(work));
  }
  std::string Feat(const std::string& work, size_t i) const { return WorkDir(D(work)).Features(capture_.frames[i]); }
  // Features of the whole capture into `work`, on `threads` threads.
  void WholeFeatures(const std::string& work, int threads = 2) {
    FeatureStageOptions o = At<FeatureStageOptions>(work);
    o.threads = threads;
    RunFeatureStage(o);
  }
};

TEST_F(ChunkedStages, FeaturesByChunkAreTheFilesOfTheWholeRun) {
  WholeFeatures("whole");
  // Chunks in reverse order, one thread each.
  const int k = 3;
  for (int c = k - 1; c >= 0; --c) {
    FeatureStageOptions o = At<FeatureStageOptions>("chunks");
    o.threads = 1;
    o.frames = {k, c};
    const FeatureStageSummary s = RunFeatureStage(o);
    EXPECT_EQ(s.extracted, ChunkOfFrames(capture_.frames.size(), k, c).size());
  }
  for (size_t i = 0; i < capture_.frames.size(); ++i)
    EXPECT_EQ(ReadFileBytes(Feat("chunks", i)), ReadFileBytes(Feat("whole", i))) << "frame " << i;
  // Chunks leave settings.txt to the whole run after them, which finds every frame done.
  const std::string settings = WorkDir(D("chunks")).FeatureSettings();
  EXPECT_FALSE(fs::exists(settings));
  FeatureStageOptions o = At<FeatureStageOptions>("chunks");
  const FeatureStageSummary all = RunFeatureStage(o);
  EXPECT_EQ(all.extracted, 0u);
  EXPECT_EQ(all.skipped, capture_.frames.size());
  EXPECT_EQ(ReadFileBytes(settings), ReadFileBytes(WorkDir(D("whole")).FeatureSettings()));
  // A chunk rerun finds its frames up to date.
  o.frames = {k, 1};
  EXPECT_EQ(RunFeatureStage(o).extracted, 0u);
}

TEST_F(ChunkedStages, ChunksRunSideBySideButNotBesideAWholeRunOrTheSameChunk) {
  const std::string folder = WorkDir(D("work")).FeaturesDir();
  FeatureStageOptions chunk1 = At<FeatureStageOptions>("work");
  chunk1.frames = {2, 1};
  {
    // Chunk 0 running: chunk 1 runs beside it, chunk 0 again and a whole run are refused.
    const FolderLock folder_lock(folder, FolderLock::Mode::kShared, "features");
    const FolderLock chunk_lock(folder, FolderLock::Mode::kExclusive, "features", ".mgps.lock.0-of-2");
    EXPECT_NO_THROW(RunFeatureStage(chunk1));
    FeatureStageOptions chunk0 = At<FeatureStageOptions>("work");
    chunk0.frames = {2, 0};
    EXPECT_NE(ErrorOf([&] { RunFeatureStage(chunk0); }).find(".mgps.lock.0-of-2"),
              std::string::npos);
    EXPECT_NE(ErrorOf([&] { RunFeatureStage(At<FeatureStageOptions>("work")); })
                  .find("in use by another mgps process"),
              std::string::npos);
  }
  {
    // A whole run going on: no chunk starts.
    const FolderLock whole(folder, FolderLock::Mode::kExclusive, "features");
    EXPECT_NE(ErrorOf([&] { RunFeatureStage(chunk1); }).find("in use by another mgps process"),
              std::string::npos);
  }
}

TEST_F(ChunkedStages, MatchByChunksMergesToTheWholeRunsFiles) {
  WholeFeatures("work");
  MatchStageOptions o = At<MatchStageOptions>("work");
  o.threads = 2;
  const MatchStageSummary whole = RunMatchStage(o);
  ASSERT_GT(whole.pairs.pairs.size(), 0u);
  const WorkDir work(D("work"));
  const std::string pairs = ReadFileBytes(work.SequentialPairs());
  const std::string pairs_text = ReadFileBytes(work.SequentialPairs() + ".txt");
  const std::string poses = ReadFileBytes(work.InitialPoses());
  for (int k : {1, 2, 3, 5}) {
    fs::remove(work.SequentialPairs());
    fs::remove(work.InitialPoses());
    size_t tried = 0;
    for (int c = 0; c < k; ++c) {
      MatchStageOptions chunk = o;
      chunk.threads = 1 + c % 2;
      chunk.frames = {k, c};
      tried += RunMatchStage(chunk).tried;
      EXPECT_TRUE(fs::exists(work.SequentialChunkPairs(k, c)));
    }
    EXPECT_FALSE(fs::exists(work.SequentialPairs())) << "a chunk writes only its chunk file";
    MatchStageOptions merge = o;
    merge.frames = {k, -1};
    merge.merge = true;
    const MatchStageSummary merged = RunMatchStage(merge);
    EXPECT_EQ(ReadFileBytes(work.SequentialPairs()), pairs) << k << " chunks";
    EXPECT_EQ(ReadFileBytes(work.SequentialPairs() + ".txt"), pairs_text) << k << " chunks";
    EXPECT_EQ(ReadFileBytes(work.InitialPoses()), poses) << k << " chunks";
    EXPECT_EQ(merged.tried, whole.tried);
    EXPECT_LE(tried, whole.tried);  // the merge's second pass tries the rest
  }
}

TEST_F(ChunkedStages, TheMergeRefusesAMissingChunkOrOneOfOtherSettings) {
  WholeFeatures("work");
  const WorkDir work(D("work"));
  MatchStageOptions o = At<MatchStageOptions>("work");
  for (int c = 0; c < 2; ++c) {
    MatchStageOptions chunk = o;
    chunk.frames = {2, c};
    RunMatchStage(chunk);
  }
  MatchStageOptions merge = o;
  merge.frames = {3, -1};
  merge.merge = true;
  // Three chunks asked, two made.
  const std::string missing = ErrorOf([&] { RunMatchStage(merge); });
  EXPECT_NE(missing.find(work.SequentialChunkPairs(3, 0)), std::string::npos) << missing;
  EXPECT_NE(missing.find("--chunks 3 --chunk 0"), std::string::npos) << missing;
  // Other settings than the chunks'.
  merge.frames = {2, -1};
  merge.window = 2;
  const std::string other = ErrorOf([&] { RunMatchStage(merge); });
  EXPECT_NE(other.find(work.SequentialChunkPairs(2, 0) + ".settings"), std::string::npos) << other;
  EXPECT_NE(other.find("other match settings"), std::string::npos) << other;
  // Features made again with other settings after the chunks.
  merge.window = o.window;
  const std::string features_settings = ReadFileBytes(work.FeatureSettings());
  WriteFileAtomic(work.FeatureSettings(), features_settings + "# other\n");
  EXPECT_NE(ErrorOf([&] { RunMatchStage(merge); }).find("from other features"),
            std::string::npos);
  WriteFileAtomic(work.FeatureSettings(), features_settings);
  // A damaged chunk file is named.
  merge.window = o.window;
  fs::resize_file(work.SequentialChunkPairs(2, 1), 20);
  EXPECT_NE(ErrorOf([&] { RunMatchStage(merge); }).find(work.SequentialChunkPairs(2, 1)),
            std::string::npos);
  EXPECT_FALSE(fs::exists(work.SequentialPairs()));
  // Made again, the merge goes through.
  MatchStageOptions chunk = o;
  chunk.frames = {2, 1};
  RunMatchStage(chunk);
  EXPECT_NO_THROW(RunMatchStage(merge));
  EXPECT_TRUE(fs::exists(work.SequentialPairs()));
}

}  // namespace
}  // namespace mgps
