// End to end on a small synthetic capture: synth -> features -> match -> loops -> optimize ->
// link, with the ATE bounds of issue 3 as assertions; corrupted loop pairs; four regions; the
// mosaic against a ground-truth rendering; bad input (a gap, a noise frame, a wrong image size).
//
// The capture and its features are generated once into the build folder and shared by the test
// processes (ctest runs each test on its own); every test writes to its own work folder.
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <functional>
#include <fstream>
#include <random>
#include <unordered_map>

#include <OpenImageIO/imageio.h>
#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "core/binary_io.h"
#include "core/error.h"
#include "core/image_io.h"
#include "core/pose_error.h"
#include "mapping/feature_stage.h"
#include "simulation/synth.h"
#include "datasets/work_dir.h"
#include "mapping/loop_closure.h"
#include "mapping/match_stage.h"
#include "stitching/ate.h"
#include "stitching/link.h"
#include "stitching/mosaic.h"
#include "stitching/optimize_stage.h"
#include "stitching/regions.h"
#include "tests/synth_scene.h"
#include "tests/test_util.h"

namespace mgps {
namespace {
namespace fs = std::filesystem;

// Default camera effects and path jitter.
SynthOptions SceneOptions() { return ::mgps::testing::SceneOptions("asphalt", 400, 320, 0.25, 0.25, 11); }

// The shared capture with its features (WORK/features), made once.
const std::string& SceneDir() {
  static const std::string dir = [] {
    const fs::path root = fs::path(MGPS_BINARY_DIR) / "test-data" / "stitching-scene-v1";
    if (fs::exists(root / "ready")) return root.string();
    const fs::path tmp = root.string() + ".tmp." + std::to_string(::getpid());
    fs::remove_all(tmp);
    const Capture c = GenerateCapture(SceneOptions(), (tmp / "capture").string());
    FeatureStageOptions f;
    f.threads = 2;
    RunFeatureStage(::mgps::testing::InFolders(f, c.dir, (tmp / "work").string()));
    WriteFileAtomic((tmp / "ready").string(), "ok\n");
    std::error_code ec;
    fs::rename(tmp, root, ec);  // another test process may have won the race
    if (ec) fs::remove_all(tmp);
    return root.string();
  }();
  return dir;
}

std::string CaptureDir() { return SceneDir() + "/capture"; }

// A fresh work folder whose features/ links to the shared features, file by file.
std::string NewWork(const std::string& name) {
  const fs::path w = ::mgps::testing::FreshTempPath("stitch_" + name);
  fs::create_directories(w / "features");
  for (const auto& e : fs::directory_iterator(fs::path(SceneDir()) / "work" / "features"))
    fs::create_symlink(e.path(), w / "features" / e.path().filename());
  return w.string();
}

struct MapResult {
  LinkResult link;
  AteResult ate;
  int corrupted = 0;
  int rejected = 0;
};

// match -> loops -> [corrupt] -> optimize (all regions) -> link, through the library.
MapResult BuildMap(const Capture& capture, const std::string& work, int regions, double corrupt = 0.0,
                   bool appearance = true, LoopStageSummary* loop_result = nullptr,
                   const std::function<void(const std::string&)>& after_match = nullptr, bool places = true) {
  MatchStageOptions match;
  match.threads = 2;
  RunMatchStage(::mgps::testing::InFolders(match, capture.dir, work));
  if (after_match) after_match(work);
  LoopStageOptions loops;
  loops.threads = 2;
  loops.appearance.enabled = appearance;
  loops.places.enabled = places;
  const LoopStageSummary lr = RunLoopStage(::mgps::testing::InFolders(loops, capture.dir, work));
  if (loop_result) *loop_result = lr;
  MapResult out;
  if (corrupt > 0) {
    // Wrong transforms on purpose: correspondences consistent with a transform 25-60 px and a
    // few degrees off, as a repeated texture or a bad RANSAC would give.
    PairsFile f = ReadPairs(WorkDir(work).LoopPairs());
    std::mt19937_64 rng(3);
    const int n = std::max(1, static_cast<int>(std::ceil(corrupt * f.pairs.size())));
    std::vector<size_t> order(f.pairs.size());
    for (size_t k = 0; k < order.size(); ++k) order[k] = k;
    std::shuffle(order.begin(), order.end(), rng);
    std::uniform_real_distribution<double> u(-1, 1);
    for (int k = 0; k < n; ++k) {
      FramePair& p = f.pairs[order[k]];
      const Rigid2 wrong = Rigid2(0.05 * u(rng), 25 + 35 * std::abs(u(rng)), 40 * u(rng)) * p.j_from_i;
      p.j_from_i = wrong;
      for (Correspondence& c : p.correspondences) c.in_j = (wrong * c.in_i.cast<double>()).cast<float>();
    }
    WritePairs(WorkDir(work).LoopPairs(), f);
    out.corrupted = n;
  }
  OptimizeStageOptions opt;
  opt.regions.regions = regions;
  opt.bundle.threads = 2;
  for (const RegionSolve& s : RunOptimizeStage(::mgps::testing::InFolders(opt, capture.dir, work)).regions)
    out.rejected += s.bundle.num_rejected;
  LinkStageOptions link;
  link.regions = regions;
  const LinkStageSummary linked = RunLinkStage(::mgps::testing::InFolders(link, capture.dir, work));
  out.link = linked;
  out.ate = ComputeCaptureAte(capture, out.link.poses, 0);
  // The stage's summary carries map 0's ATE against the capture's truth (as frames.csv stores it:
  // `capture` may be the generator's, with its truth unrounded).
  EXPECT_TRUE(linked.has_truth);
  EXPECT_NEAR(linked.ate.rmse_px, out.ate.rmse_px, 1e-6);
  EXPECT_EQ(linked.ate.frames, out.ate.frames);
  return out;
}

TEST(EndToEnd, SingleRegionMeetsTheAteBounds) {
  const Capture capture = ReadCapture(CaptureDir());
  const std::string work = NewWork("single");
  const MapResult r = BuildMap(capture, work, 1);
  ASSERT_EQ(r.link.map_sizes.size(), 1u) << "maps";
  EXPECT_EQ(r.link.poses.size(), capture.frames.size());
  EXPECT_EQ(r.ate.frames, capture.frames.size());
  EXPECT_LE(r.ate.rmse_px, 1.0);
  EXPECT_LE(r.ate.max_px, 3.0);
  std::cout << "single region: " << capture.frames.size() << " frames, ATE rmse " << r.ate.rmse_px
            << " px, max " << r.ate.max_px << " px\n";
  // poses.csv starts index,x,y,theta; database.txt has two lines a frame.
  const std::string poses = ReadFileBytes(WorkDir(work).Poses());
  EXPECT_NE(poses.find("\nindex,x,y,theta,component,region,residual,scale\n"), std::string::npos);
  EXPECT_EQ(ReadPoseTable(WorkDir(work).Poses()).size(), capture.frames.size());
  std::ifstream db(work + "/database.txt");
  size_t lines = 0;
  for (std::string line; std::getline(db, line);) ++lines;
  EXPECT_EQ(lines, 2 * capture.frames.size());
}

TEST(EndToEnd, FourRegionsLinkedStayWithinOnePointFiveOfOne) {
  const Capture capture = ReadCapture(CaptureDir());
  const MapResult one = BuildMap(capture, NewWork("one"), 1);
  const MapResult four = BuildMap(capture, NewWork("four"), 4);
  ASSERT_EQ(four.link.map_sizes.size(), 1u);
  EXPECT_GE(four.link.pieces.size(), 4u);
  EXPECT_LE(four.ate.rmse_px, 1.5 * one.ate.rmse_px);
  std::cout << "ATE rmse 1 region " << one.ate.rmse_px << " px, 4 regions " << four.ate.rmse_px << " px\n";
}

TEST(EndToEnd, CorruptedLoopPairsAreRejected) {
  const Capture capture = ReadCapture(CaptureDir());
  const MapResult clean = BuildMap(capture, NewWork("clean"), 1);
  const MapResult bad = BuildMap(capture, NewWork("corrupt"), 1, 0.05);
  EXPECT_GE(bad.corrupted, 1);
  EXPECT_GE(bad.rejected, bad.corrupted);
  EXPECT_LE(bad.ate.rmse_px, 2.0 * clean.ate.rmse_px);
  std::cout << "ATE rmse clean " << clean.ate.rmse_px << " px, with " << bad.corrupted
            << " corrupted loop pairs " << bad.ate.rmse_px << " px (" << bad.rejected << " pairs rejected)\n";
}

// Rounds relax the chained poses (RelaxPoses): with a prediction check as tight as the chain's
// drift (2 px on this capture, as 60 px is at the far ends of 6 m sweeps), candidates that
// matched but missed the chained prediction agree with the relaxed poses of the next round;
// every pair they add is right.
TEST(EndToEnd, RoundsRelaxThePosesAndCheckTheMissedCandidatesAgain) {
  const Capture capture = ReadCapture(CaptureDir());
  LoopStageSummary r[2];
  for (const bool relax : {false, true}) {
    const std::string work = NewWork(relax ? "relax-on" : "relax-off");
    MatchStageOptions match;
    match.threads = 2;
    RunMatchStage(::mgps::testing::InFolders(match, capture.dir, work));
    LoopStageOptions loops;
    loops.threads = 2;
    loops.max_deviation_px = 2.0;
    loops.relax = relax;
    r[relax] = RunLoopStage(::mgps::testing::InFolders(loops, capture.dir, work));
  }
  EXPECT_EQ(r[0].rechecked, 0u);
  EXPECT_GE(r[1].rechecked, 3u);
  EXPECT_GE(r[1].loops.pairs.size(), r[0].loops.pairs.size() + r[1].rechecked);
  std::unordered_map<FrameId, Rigid2> truth;
  for (const FrameRecord& f : capture.frames) truth[f.index] = f.truth_map_from_frame;
  const Eigen::Vector2d c = FrameCentre(capture.info.camera.width, capture.info.camera.height);
  // Off the rigid truth by no more than the pairs of the chained rounds are (height jitter and
  // lens: a few px at the frame centre), far from a wrong pair's tens of px.
  double worst[2] = {0, 0};
  for (const bool relax : {false, true})
    for (const FramePair& p : r[relax].loops.pairs)
      worst[relax] = std::max(worst[relax], (p.j_from_i * c - truth[p.j].Inverse() * truth[p.i] * c).norm());
  EXPECT_LE(worst[1], std::max(worst[0] * 1.5, 5.0));
  std::cout << "relaxed rounds: " << r[1].loops.pairs.size() << " loop pairs (" << r[1].rechecked
            << " rechecked) against " << r[0].loops.pairs.size() << " with chained poses only; worst offset from the rigid truth "
            << worst[1] << " px against " << worst[0] << "\n";
}

TEST(EndToEnd, MosaicMatchesTheGroundTruthRendering) {
  const Capture capture = ReadCapture(CaptureDir());
  const std::string work = NewWork("mosaic");
  const MapResult r = BuildMap(capture, work, 1);
  // Estimated poses moved into the truth map frame, against the exact poses.
  std::vector<MosaicFrame> est, tru, shifted;
  for (const FramePose& p : r.link.poses) {
    const FrameRecord& f = capture.frames[p.index];
    ASSERT_EQ(f.index, p.index);
    est.push_back({p.index, capture.ImagePath(f), Sim2(r.ate.truth_from_estimate) * p.Similarity()});
    tru.push_back({p.index, capture.ImagePath(f), Sim2(f.truth_scale, f.truth_map_from_frame.theta, f.truth_map_from_frame.t)});
    // A control with doubled features: every other frame 2 px off.
    MosaicFrame s = tru.back();
    if (p.index % 2) s.map_from_frame.t += Eigen::Vector2d(2.0, 0.0);
    shifted.push_back(s);
  }
  MosaicOptions o;
  o.threads = 2;
  MosaicRenderer truth(capture.info.camera, tru, o);
  MosaicRenderer mine(capture.info.camera, est, o);
  MosaicRenderer control(capture.info.camera, shifted, o);
  // Compare the same map rectangle at 100% zoom: the inner part of the truth mosaic.
  const int cw = truth.width() / 2, ch = truth.height() / 2;
  const cv::Rect rect(truth.width() / 4, truth.height() / 4, cw, ch);
  auto render_at = [&](const MosaicRenderer& m, cv::Mat* cover) {
    const cv::Rect moved(rect.x + truth.x0() - m.x0(), rect.y + truth.y0() - m.y0(), cw, ch);
    return m.Render(1.0, moved, cover);
  };
  cv::Mat cover_t, cover_m, cover_c;
  const cv::Mat a = render_at(truth, &cover_t), b = render_at(mine, &cover_m), c = render_at(control, &cover_c);
  auto stats = [&](const cv::Mat& x, const cv::Mat& cover) {
    cv::Mat diff, both;
    cv::absdiff(a, x, diff);
    cv::bitwise_and(cover_t, cover, both);
    std::vector<int> hist(256, 0);
    size_t n = 0;
    double sum = 0;
    for (int v = 0; v < diff.rows; ++v)
      for (int u = 0; u < diff.cols; ++u)
        if (both.at<uchar>(v, u)) {
          ++hist[diff.at<uchar>(v, u)];
          sum += diff.at<uchar>(v, u);
          ++n;
        }
    size_t acc = 0;
    int p99 = 0;
    for (int k = 0; k < 256; ++k) {
      acc += hist[k];
      if (acc >= 0.99 * n) {
        p99 = k;
        break;
      }
    }
    return std::make_pair(sum / std::max<size_t>(n, 1), p99);
  };
  const auto mine_stats = stats(b, cover_m), control_stats = stats(c, cover_c);
  std::cout << "mosaic vs ground truth: mean |diff| " << mine_stats.first << ", p99 " << mine_stats.second
            << "; control (2 px doubled) mean " << control_stats.first << ", p99 " << control_stats.second << "\n";
  EXPECT_LT(mine_stats.first, 1.5);
  EXPECT_LT(mine_stats.first, 0.25 * control_stats.first);
  EXPECT_LT(mine_stats.second, control_stats.second);
}

TEST(BadInput, AGapSplitsTheMapIntoComponents) {
  Capture capture = ReadCapture(CaptureDir());
  // Keep the first 4 frames of sweep 0, then jump to sweep 3: nothing overlaps across the gap.
  const int first_sweep = 4;
  std::vector<size_t> sweep_start = {0};
  for (size_t k = 1; k < capture.frames.size(); ++k)
    if (AngleDistance(capture.frames[k].truth_map_from_frame.theta, capture.frames[k - 1].truth_map_from_frame.theta) > M_PI / 2)
      sweep_start.push_back(k);
  ASSERT_GE(sweep_start.size(), 5u);
  capture.frames.erase(capture.frames.begin() + first_sweep, capture.frames.begin() + sweep_start[3]);
  const std::string work = NewWork("gap");
  const MapResult r = BuildMap(::mgps::testing::WriteCaptureCopy(capture, work + "/capture"), work, 1);
  EXPECT_EQ(r.link.map_sizes.size(), 2u);
  std::set<int> components;
  for (const FramePose& p : ReadPoseTable(WorkDir(work).Poses())) components.insert(p.component);
  EXPECT_EQ(components, (std::set<int>{0, 1}));
  EXPECT_EQ(r.link.map_sizes[1], static_cast<size_t>(first_sweep));
}

// Frames missing in the middle of a sweep: the pieces either side do not overlap, and the
// extrapolated poses of the second are off by the gap, so only appearance joins the map.
// The shared capture with three frames cut from the middle of its second sweep; the frames
// either side of the gap are then at positions *middle - 2 and *middle - 1.
Capture CaptureWithAGapInSweepTwo(size_t* middle) {
  Capture capture = ReadCapture(CaptureDir());
  std::vector<size_t> sweep_start = {0};
  for (size_t k = 1; k < capture.frames.size(); ++k)
    if (AngleDistance(capture.frames[k].truth_map_from_frame.theta, capture.frames[k - 1].truth_map_from_frame.theta) > M_PI / 2)
      sweep_start.push_back(k);
  EXPECT_GE(sweep_start.size(), 3u);
  *middle = (sweep_start[1] + sweep_start[2]) / 2;
  EXPECT_GE(sweep_start[2] - sweep_start[1], 6u);
  capture.frames.erase(capture.frames.begin() + *middle - 1, capture.frames.begin() + *middle + 2);
  return ::mgps::testing::WriteCaptureCopy(capture, NewWork("sweepgap") + "/capture");
}

TEST(BadInput, AGapInsideASweepIsJoinedByAppearance) {
  size_t middle = 0;
  const Capture capture = CaptureWithAGapInSweepTwo(&middle);
  LoopStageSummary without_loops, with_loops;
  const MapResult without = BuildMap(capture, NewWork("sweepgap-off"), 1, 0.0, false, &without_loops);
  const MapResult with = BuildMap(capture, NewWork("sweepgap-on"), 1, 0.0, true, &with_loops);
  EXPECT_EQ(without_loops.appearance_candidates, 0u);
  EXPECT_GE(without.link.map_sizes.size(), 2u) << "the gap no longer breaks the sequence: the test tests nothing";
  EXPECT_GE(with_loops.pieces, 2);
  EXPECT_GE(with_loops.appearance_verified, 1u);
  ASSERT_EQ(with.link.map_sizes.size(), 1u);
  EXPECT_EQ(with.link.poses.size(), capture.frames.size());
  EXPECT_LE(with.ate.rmse_px, 1.0);
  EXPECT_LE(with.ate.max_px, 3.0);
  std::cout << "gap inside a sweep: " << without.link.map_sizes.size() << " maps without appearance, "
            << with.link.map_sizes.size() << " with (" << with_loops.appearance_verified << " of "
            << with_loops.appearance_candidates << " pairs verified), ATE rmse " << with.ate.rmse_px << " px\n";
}

// A wrong sequential pair across the gap (as a repeated layout gives: the frames either side
// match at a false offset) is the only pair between the two halves: a bridge. The pairs found by
// appearance overrule it, and the map comes out right; without them it comes out bent.
TEST(BadInput, AWrongPairAcrossAGapIsOverruledByAppearance) {
  size_t middle = 0;
  const Capture capture = CaptureWithAGapInSweepTwo(&middle);
  const FrameRecord& a = capture.frames[middle - 2];
  const FrameRecord& b = capture.frames[middle - 1];
  auto inject = [&](const std::string& work) {
    PairsFile f = ReadPairs(WorkDir(work).SequentialPairs());
    for (const FramePair& p : f.pairs) ASSERT_FALSE(p.i == a.index && p.j == b.index) << "the gap no longer breaks the sequence";
    FramePair wrong;
    wrong.i = a.index;
    wrong.j = b.index;
    wrong.j_from_i = Rigid2(0.0, 150.0, -90.0) * b.truth_map_from_frame.Inverse() * a.truth_map_from_frame;
    for (int k = 0; k < 20; ++k) {
      const Eigen::Vector2d p_i(15.0 * k + 7, 11.0 * (k % 7) + 40);
      wrong.correspondences.push_back({p_i.cast<float>(), (wrong.j_from_i * p_i).cast<float>()});
    }
    wrong.matches = 45;
    wrong.rms = 0.6;
    f.pairs.push_back(wrong);
    WritePairs(WorkDir(work).SequentialPairs(), f);
  };
  LoopStageSummary without_loops, with_loops;
  const MapResult without = BuildMap(capture, NewWork("wrongbridge-off"), 1, 0.0, false, &without_loops, inject);
  const MapResult with = BuildMap(capture, NewWork("wrongbridge-on"), 1, 0.0, true, &with_loops, inject);
  ASSERT_EQ(without.link.map_sizes.size(), 1u);
  EXPECT_GE(without.ate.max_px, 50.0) << "the wrong pair no longer bends the map: the test tests nothing";
  EXPECT_GE(with_loops.bridges_checked, 1u);
  EXPECT_EQ(with_loops.overruled, 1u);
  ASSERT_EQ(with.link.map_sizes.size(), 1u);
  EXPECT_EQ(with.link.poses.size(), capture.frames.size());
  EXPECT_LE(with.ate.rmse_px, 1.0);
  EXPECT_LE(with.ate.max_px, 3.0);
  std::cout << "wrong pair across a gap: ATE max " << without.ate.max_px << " px without appearance, "
            << with.ate.max_px << " px with (" << with_loops.overruled << " of " << with_loops.bridges_checked
            << " bridges overruled, " << with_loops.appearance_verified << " pairs by appearance)\n";
}

// A frame whose content the ground holds a second time (a photo made tileable by cloning): the
// frames that see the copy agree with each other on the wrong place, and no pair contradicts
// them. Here the pairs of a frame in the middle of sweep two are replaced by pairs with every
// frame that overlaps the place 600 px along the sweep, 12 inliers each as a copied patch gives.
// The place test localizes the frame among the frames it has no pair with and keeps the place
// that explains its overlap; without it the frame stays off.
TEST(BadInput, AFrameOnACopyOfItsContentIsMovedToItsPlace) {
  const Capture capture = ReadCapture(CaptureDir());
  std::vector<size_t> sweep_start = {0};
  for (size_t k = 1; k < capture.frames.size(); ++k)
    if (AngleDistance(capture.frames[k].truth_map_from_frame.theta, capture.frames[k - 1].truth_map_from_frame.theta) > M_PI / 2)
      sweep_start.push_back(k);
  ASSERT_GE(sweep_start.size(), 3u);
  const FrameRecord& f = capture.frames[(sweep_start[1] + sweep_start[2]) / 2];
  const Rigid2 copy = Rigid2(0.0, 600.0, 0.0) * f.truth_map_from_frame;
  const int w = capture.info.camera.width, h = capture.info.camera.height;
  size_t injected = 0;
  auto inject = [&](const std::string& work) {
    PairsFile s = ReadPairs(WorkDir(work).SequentialPairs());
    s.pairs.erase(std::remove_if(s.pairs.begin(), s.pairs.end(), [&](const FramePair& p) { return p.i == f.index || p.j == f.index; }),
                  s.pairs.end());
    injected = 0;
    for (const FrameRecord& g : capture.frames) {
      if (g.index == f.index) continue;
      FramePair p;
      p.i = std::min(f.index, g.index);
      p.j = std::max(f.index, g.index);
      const Rigid2& map_from_i = p.i == f.index ? copy : g.truth_map_from_frame;
      const Rigid2& map_from_j = p.j == f.index ? copy : g.truth_map_from_frame;
      p.j_from_i = map_from_j.Inverse() * map_from_i;
      if (FootprintOverlap(p.j_from_i, w, h) < 0.2) continue;
      for (int y = 8; y < h && p.correspondences.size() < 12; y += 37)
        for (int x = 8; x < w && p.correspondences.size() < 12; x += 53) {
          const Eigen::Vector2d a(x, y), b = p.j_from_i * a;
          if (b.x() >= 0 && b.x() < w && b.y() >= 0 && b.y() < h) p.correspondences.push_back({a.cast<float>(), b.cast<float>()});
        }
      if (p.correspondences.size() < 12) continue;
      p.matches = 30;
      p.rms = 0.3;
      s.pairs.push_back(p);
      ++injected;
    }
    WritePairs(WorkDir(work).SequentialPairs(), s);
    std::vector<const FramePair*> all;
    for (const FramePair& p : s.pairs) all.push_back(&p);
    WritePoseTable(WorkDir(work).InitialPoses(), ChainCapture(capture, all, nullptr, /*bridge_gaps=*/true));
  };
  LoopStageSummary without_loops, with_loops;
  const MapResult without = BuildMap(capture, NewWork("copy-off"), 1, 0.0, true, &without_loops, inject, false);
  const MapResult with = BuildMap(capture, NewWork("copy-on"), 1, 0.0, true, &with_loops, inject, true);
  EXPECT_GE(injected, 3u);
  ASSERT_EQ(without.link.map_sizes.size(), 1u);
  EXPECT_GE(without.ate.max_px, 50.0) << "the pairs on the copy no longer hold the frame off: the test tests nothing";
  EXPECT_GE(with_loops.place_tested, 1u);
  EXPECT_GE(with_loops.place_verified, 1u);
  EXPECT_EQ(with_loops.place_moved, 1u);
  EXPECT_GE(with_loops.place_rejected, injected);
  ASSERT_EQ(with.link.map_sizes.size(), 1u);
  EXPECT_EQ(with.link.poses.size(), capture.frames.size());
  EXPECT_LE(with.ate.rmse_px, 1.0);
  EXPECT_LE(with.ate.max_px, 3.0);
  std::cout << "a frame on a copy of its content: ATE max " << without.ate.max_px << " px without the place test, "
            << with.ate.max_px << " px with (" << with_loops.place_tested << " frames tested, "
            << with_loops.place_verified << " pairs by appearance, " << with_loops.place_rejected << " rejected)\n";
}

// A return sweep driven backwards (the robot reverses instead of turning round) is a sweep of
// its own for the regions, and the capture maps as well as the one that turns.
TEST(BadInput, ASweepDrivenBackwardsMapsLikeOneThatTurns) {
  SynthOptions o = SceneOptions();
  o.faults.backwards_sweeps = 1;
  const fs::path root = ::mgps::testing::FreshTempPath("stitch_backwards");
  const Capture capture = GenerateCapture(o, (root / "capture").string());
  const Capture turned = ReadCapture(CaptureDir());
  ASSERT_EQ(capture.frames.size(), turned.frames.size());
  int same_heading = 0;
  for (size_t k = 0; k < capture.frames.size(); ++k)
    same_heading += AngleDistance(capture.frames[k].truth_map_from_frame.theta, turned.frames[k].truth_map_from_frame.theta) < 0.5;
  EXPECT_LT(same_heading, static_cast<int>(capture.frames.size())) << "no sweep was driven backwards";
  std::vector<FramePose> truth;
  std::vector<FramePose> turned_truth;
  for (const auto& [c, out] : {std::pair(&capture, &truth), std::pair(&turned, &turned_truth)}) {
    for (const FrameRecord& f : c->frames) {
      FramePose p;
      p.index = f.index;
      p.map_from_frame = f.truth_map_from_frame;
      out->push_back(p);
    }
  }
  EXPECT_EQ(DetectSweeps(capture, truth).size(), DetectSweeps(turned, turned_truth).size());
  const std::string work = (root / "work").string();
  FeatureStageOptions features;
  features.threads = 2;
  RunFeatureStage(::mgps::testing::InFolders(features, capture.dir, work));
  for (int regions : {1, 3}) {
    const MapResult r = BuildMap(capture, work, regions);
    ASSERT_EQ(r.link.map_sizes.size(), 1u) << regions << " regions";
    EXPECT_EQ(r.link.poses.size(), capture.frames.size());
    EXPECT_LE(r.ate.rmse_px, 1.0) << regions << " regions";
    EXPECT_LE(r.ate.max_px, 3.0) << regions << " regions";
  }
}

// A sweep with what goes wrong on real ground (synth's sweep faults): a gap, a blank frame and a
// patch of smooth ground. One map of every frame that has texture; the blank one is left out
// and the summary says why.
TEST(BadInput, ASweepWithAGapABlankFrameAndASmoothPatchMapsAsOne) {
  SynthOptions o = SceneOptions();
  o.faults.gaps = 1;
  o.faults.gap_frames = 3;
  o.faults.blank_frames = 1;
  o.faults.smooth_patch_mm = 40;
  const fs::path root = ::mgps::testing::FreshTempPath("stitch_faults");
  const Capture capture = GenerateCapture(o, (root / "capture").string());
  EXPECT_EQ(capture.frames.size() + 3, ReadCapture(CaptureDir()).frames.size()) << "the gap drops 3 frames";
  // The blank frame: flat grey and noise.
  int blank = -1;
  for (const FrameRecord& f : capture.frames) {
    cv::Scalar mean, stddev;
    cv::meanStdDev(cv::imread(capture.ImagePath(f), cv::IMREAD_GRAYSCALE), mean, stddev);
    if (stddev[0] < 4) {
      EXPECT_EQ(blank, -1) << "one blank frame";
      blank = f.index;
    }
  }
  ASSERT_GE(blank, 0);
  const std::string work = (root / "work").string();
  FeatureStageOptions f;
  f.threads = 2;
  RunFeatureStage(::mgps::testing::InFolders(f, capture.dir, work));
  LoopStageSummary loops;
  const MapResult r = BuildMap(capture, work, 1, 0.0, true, &loops);
  ASSERT_EQ(r.link.map_sizes.size(), 1u);
  EXPECT_EQ(r.link.unposed, std::vector<FrameId>{blank});
  ASSERT_EQ(r.link.unposed_reason.size(), 1u);
  EXPECT_NE(r.link.unposed_reason[0].find("too few keypoints"), std::string::npos) << r.link.unposed_reason[0];
  EXPECT_NE(ReadFileBytes(WorkDir(work).Poses()).find("# unposed frame " + std::to_string(blank) + ": too few keypoints"),
            std::string::npos);
  EXPECT_LE(r.ate.rmse_px, 1.0);
  EXPECT_LE(r.ate.max_px, 3.0);
  std::cout << "sweep faults: " << capture.frames.size() << " frames, " << loops.pieces << " pieces, "
            << loops.appearance_verified << " pairs by appearance, 1 map, ATE rmse " << r.ate.rmse_px << " px\n";
  fs::remove_all(root);
}

TEST(BadInput, ANoiseFrameIsReportedAndBridged) {
  const Capture capture = ReadCapture(CaptureDir());
  const std::string work = NewWork("noise");
  const int bad = 3;
  cv::Mat noise(capture.info.camera.height, capture.info.camera.width, CV_8U);
  cv::RNG rng(5);
  rng.fill(noise, cv::RNG::UNIFORM, 0, 256);
  const std::string feat = WorkDir(work).Features(capture.frames[bad]);
  fs::remove(feat);
  WriteFeatures(feat, ExtractSift(noise, SiftOptions()));
  MatchStageOptions o;
  o.threads = 2;
  const MatchStageSummary m = RunMatchStage(::mgps::testing::InFolders(o, capture.dir, work));
  EXPECT_EQ(m.pairs.unmatched, std::vector<FrameId>{bad});
  // With 50% overlap along a sweep the frames either side of the noise do not overlap: the
  // chain falls apart, the second part is placed by extrapolation, and loops join it again.
  EXPECT_EQ(m.initial_poses.size(), capture.frames.size() - 1);
  for (const FramePose& p : m.initial_poses) EXPECT_EQ(p.component, m.initial_poses[0].component);
  const MapResult r = BuildMap(capture, work, 1);
  EXPECT_EQ(r.link.unposed, std::vector<FrameId>{bad});
  EXPECT_LE(r.ate.rmse_px, 1.0);
}

TEST(BadInput, AnImageOfAnotherSizeIsAFileErrorNamingIt) {
  const fs::path copy = ::mgps::testing::FreshTempPath("stitch_size");
  fs::copy(CaptureDir(), copy, fs::copy_options::recursive);
  const Capture capture = ReadCapture(copy.string());
  const std::string image = capture.ImagePath(capture.frames[2]);
  WriteImage(image, cv::Mat(100, 120, CV_8U, cv::Scalar(128)));
  try {
    RunFeatureStage(::mgps::testing::InFolders(FeatureStageOptions(), capture.dir, (copy / "work").string()));
    FAIL() << "no error for a wrong-size image";
  } catch (const FileError& e) {
    EXPECT_EQ(e.path(), image);
    EXPECT_NE(std::string(e.what()).find("120x100"), std::string::npos);
  }
  // The mosaic renderer refuses it too, naming the file.
  std::vector<MosaicFrame> frames = {{2, image, Sim2()}};
  MosaicRenderer renderer(capture.info.camera, frames, MosaicOptions());
  EXPECT_THROW(renderer.Render(1.0, cv::Rect(0, 0, 64, 64)), FileError);
  // A missing .feat names the file and the stage to run.
  try {
    LoadFrameFeatures((copy / "nowork").string(), capture.frames[0]);
    FAIL();
  } catch (const FileError& e) {
    EXPECT_NE(std::string(e.what()).find("run mgps features"), std::string::npos);
  }
}

int RunCommand(const std::string& command) {
  const int status = std::system((command + " > /dev/null 2>&1").c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

TEST(CommandLine, StagesChainOnTheSameTwoFolders) {
  const char* bin = std::getenv("MGPS_BIN");
  if (!bin) GTEST_SKIP() << "MGPS_BIN not set (run under ctest)";
  const std::string m = bin, work = NewWork("cli"), cap = CaptureDir();
  const std::string io = " --capture " + cap + " --work " + work + " --quiet --threads 2";
  ASSERT_EQ(RunCommand(m + " match" + io), 0);
  ASSERT_EQ(RunCommand(m + " loops" + io), 0);
  ASSERT_EQ(RunCommand(m + " optimize" + io + " --regions 2 --region 0"), 0);
  ASSERT_EQ(RunCommand(m + " optimize" + io + " --regions 2 --region 1"), 0);
  ASSERT_EQ(RunCommand(m + " link" + io + " --regions 2"), 0);
  ASSERT_EQ(RunCommand(m + " mosaic" + io + " --outlines --path --loop-edges --preview-scale 0.25"), 0);
  EXPECT_TRUE(fs::exists(work + "/poses.csv"));
  EXPECT_TRUE(fs::exists(work + "/mosaic/preview.png"));
  EXPECT_EQ(cv::imread(work + "/mosaic/preview.png").channels(), 3);
  // The BigTIFF: tiled, several levels, each smaller by two.
  auto in = OIIO::ImageInput::open(work + "/mosaic/mosaic.tif");
  ASSERT_TRUE(in);
  EXPECT_EQ(in->spec().tile_width, 256);
  int levels = 0, last_width = 0;
  while (in->seek_subimage(levels, 0)) {
    if (levels > 0) {
      EXPECT_EQ(in->spec().width, (last_width + 1) / 2);
      EXPECT_EQ(in->spec().get_int_attribute("tiff:subfiletype", 0), 1);  // REDUCEDIMAGE
    }
    last_width = in->spec().width;
    ++levels;
  }
  EXPECT_GE(levels, 2);
  in->close();
  EXPECT_EQ(ReadFileBytes(work + "/mosaic/mosaic.tif").substr(0, 4), std::string("II+\0", 4));  // BigTIFF
  // Region mismatch and a missing region are clear errors.
  EXPECT_EQ(RunCommand(m + " link" + io + " --regions 3"), 1);
  EXPECT_EQ(RunCommand(m + " optimize" + io + " --regions 2 --region 5"), 2);
}

}  // namespace
}  // namespace mgps
