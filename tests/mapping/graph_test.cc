// Pairs and pose-table files (round trip, corrupt input), the match graph, footprint overlap and
// the spatial index of loop candidates (against all pairs).
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>
#include <set>

#include <gtest/gtest.h>

#include "core/binary_io.h"
#include "core/error.h"
#include "mapping/appearance.h"
#include "mapping/frame_matcher.h"
#include "mapping/loop_closure.h"
#include "mapping/match_graph.h"
#include "mapping/pairs.h"
#include "datasets/pose_table.h"

namespace mgps {
namespace {
namespace fs = std::filesystem;

std::string TempDir(const std::string& name) {
  const fs::path p = fs::temp_directory_path() / ("mgps_mapping_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(p);
  fs::create_directories(p);
  return p.string();
}

FramePair MakePair(FrameId i, FrameId j, const Rigid2& j_from_i, int n) {
  FramePair p;
  p.i = i;
  p.j = j;
  p.j_from_i = j_from_i;
  p.matches = n + 3;
  p.rms = 0.25;
  for (int k = 0; k < n; ++k) {
    const Eigen::Vector2d a(10.0 * k, 5.0 * k + 1);
    p.correspondences.push_back({a.cast<float>(), (j_from_i * a).cast<float>()});
  }
  return p;
}

TEST(PairsFile, RoundTripsAndWritesATextTwin) {
  const std::string dir = TempDir("pairs");
  PairsFile f;
  f.kind = PairKind::kLoop;
  f.pairs.push_back(MakePair(0, 1, Rigid2(0.1, 300, -2), 20));
  f.pairs.push_back(MakePair(3, 17, Rigid2(3.1, 600, 800), 5));
  f.pairs.back().kind = PairKind::kLoop;
  f.unmatched = {7, 9};
  f.failed_candidates = {{2, 15}};
  const std::string path = dir + "/loops.pairs";
  WritePairs(path, f);
  const PairsFile g = ReadPairs(path);
  ASSERT_EQ(g.pairs.size(), 2u);
  EXPECT_EQ(g.kind, PairKind::kLoop);
  EXPECT_EQ(g.pairs[1].i, 3);
  EXPECT_EQ(g.pairs[1].j, 17);
  EXPECT_EQ(g.pairs[1].kind, PairKind::kLoop);
  EXPECT_DOUBLE_EQ(g.pairs[1].j_from_i.theta, 3.1);
  EXPECT_EQ(g.pairs[0].inliers(), 20);
  EXPECT_EQ(g.pairs[0].matches, 23);
  EXPECT_FLOAT_EQ(g.pairs[0].correspondences[4].in_j.x(), f.pairs[0].correspondences[4].in_j.x());
  EXPECT_EQ(g.unmatched, f.unmatched);
  EXPECT_EQ(g.failed_candidates, f.failed_candidates);
  const std::string text = ReadFileBytes(path + ".txt");
  EXPECT_NE(text.find("# unmatched frames: 7 9"), std::string::npos);
  EXPECT_NE(text.find("3 17 loop 5 8"), std::string::npos);
}

TEST(PairsFile, RejectsCorruptAndForeignFiles) {
  const std::string dir = TempDir("corrupt");
  PairsFile f;
  f.pairs.push_back(MakePair(0, 1, Rigid2(0.1, 300, -2), 20));
  const std::string path = dir + "/s.pairs";
  WritePairs(path, f);
  std::string bytes = ReadFileBytes(path);
  bytes[bytes.size() - 3] ^= 0x5a;
  WriteFileAtomic(path, bytes);
  try {
    ReadPairs(path);
    FAIL() << "corrupt file accepted";
  } catch (const FileError& e) {
    EXPECT_NE(std::string(e.what()).find(path), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("checksum"), std::string::npos);
  }
  WriteFileAtomic(path, "not a pairs file at all, but long enough to have a header......");
  EXPECT_THROW(ReadPairs(path), FileError);
  EXPECT_THROW(ReadPairs(dir + "/missing.pairs"), FileError);
}

TEST(PoseTable, RoundTripsAndNamesTheBadLine) {
  const std::string dir = TempDir("poses");
  std::vector<FramePose> poses(2);
  poses[0].index = 4;
  poses[0].map_from_frame = Rigid2(-3.0, 12.5, -7.25);
  poses[0].component = 1;
  poses[0].region = 2;
  poses[0].residual = 0.5;
  poses[1].index = 5;
  const std::string path = dir + "/poses.csv";
  WritePoseTable(path, poses, {"hello"});
  const std::string text = ReadFileBytes(path);
  EXPECT_EQ(text.rfind("# hello\nindex,x,y,theta,", 0), 0u);
  const std::vector<FramePose> back = ReadPoseTable(path);
  ASSERT_EQ(back.size(), 2u);
  EXPECT_EQ(back[0].index, 4);
  EXPECT_NEAR(back[0].map_from_frame.theta, -3.0, 1e-12);
  EXPECT_NEAR(back[0].map_from_frame.t.y(), -7.25, 1e-9);
  EXPECT_EQ(back[0].component, 1);
  EXPECT_EQ(back[0].region, 2);
  WriteFileAtomic(path, "index,x,y,theta\n1,2,abc,4\n");
  try {
    ReadPoseTable(path);
    FAIL();
  } catch (const FileError& e) {
    EXPECT_NE(std::string(e.what()).find("poses.csv:2"), std::string::npos);
  }
}

TEST(MatchGraph, ComponentsAndChainedPoses) {
  // 0-1-2 chained, 3-4 separate, 5 alone.
  const Rigid2 step(0.2, -300, 10);  // j_from_i
  std::vector<FramePair> pairs = {MakePair(0, 1, step, 30), MakePair(1, 2, step, 30),
                                  MakePair(0, 2, step * step, 10), MakePair(3, 4, step, 20)};
  std::vector<const FramePair*> ptrs;
  for (const FramePair& p : pairs) ptrs.push_back(&p);
  const MatchGraph g = MatchGraph::Build({0, 1, 2, 3, 4, 5}, ptrs);
  EXPECT_EQ(g.num_components, 2);
  EXPECT_EQ(g.component[0], 0);
  EXPECT_EQ(g.component[2], 0);
  EXPECT_EQ(g.component[3], 1);
  EXPECT_EQ(g.component[5], -1);
  const std::vector<FramePose> poses = ChainPoses(g);
  ASSERT_EQ(poses.size(), 5u);
  // map_from_2 = (2_from_0)^-1 with frame 0 at the identity.
  const Rigid2 expect = (step * step).Inverse();
  EXPECT_NEAR((poses[2].map_from_frame.t - expect.t).norm(), 0.0, 1e-9);
  EXPECT_NEAR(AngleDistance(poses[2].map_from_frame.theta, expect.theta), 0.0, 1e-12);
  EXPECT_EQ(poses[3].component, 1);
  EXPECT_NEAR(poses[3].map_from_frame.t.norm(), 0.0, 1e-12);  // root of its component
}

TEST(FootprintOverlap, KnownShifts) {
  EXPECT_NEAR(FootprintOverlap(Rigid2::Identity(), 100, 50), 1.0, 1e-4);
  EXPECT_NEAR(FootprintOverlap(Rigid2(0, 50, 0), 100, 50), 0.5, 1e-4);
  EXPECT_NEAR(FootprintOverlap(Rigid2(0, 50, 25), 100, 50), 0.25, 1e-4);
  EXPECT_NEAR(FootprintOverlap(Rigid2(0, 150, 0), 100, 50), 0.0, 1e-6);
  // Turned round about the frame centre: the same footprint.
  const Eigen::Vector2d c(49.5, 24.5);
  const Rigid2 turn(M_PI, c - Rigid2(M_PI, 0, 0).R() * c);
  EXPECT_NEAR(FootprintOverlap(turn, 100, 50), 1.0, 1e-3);
}

TEST(LoopCandidates, SpatialIndexFindsWhatAllPairsFind) {
  // A zig-zag of 6 sweeps x 20 frames, 400x300 frames, 200 px along, 180 px across.
  std::vector<FramePose> poses;
  std::unordered_map<FrameId, int> position;
  std::mt19937_64 rng(1);
  std::normal_distribution<double> n(0, 5);
  for (int s = 0; s < 6; ++s)
    for (int k = 0; k < 20; ++k) {
      FramePose p;
      p.index = s * 20 + k;
      const double x = (s % 2 ? 19 - k : k) * 200.0 + n(rng), y = s * 180.0 + n(rng);
      const double theta = s % 2 ? M_PI : 0.0;
      const Eigen::Vector2d c(199.5, 149.5);
      p.map_from_frame = Rigid2(theta, Eigen::Vector2d(x, y) + c - Rigid2(theta, 0, 0).R() * c);
      position[p.index] = p.index;
      poses.push_back(p);
    }
  LoopCandidateOptions o;
  o.max_per_frame = 0;
  const auto found = FindLoopCandidates(poses, 400, 300, position, {}, o);
  std::set<std::pair<int, int>> fast;
  for (const LoopCandidate& c : found) fast.insert({c.i, c.j});
  std::set<std::pair<int, int>> all;
  for (const FramePose& a : poses)
    for (const FramePose& b : poses) {
      if (b.index - a.index < o.min_sequence_gap) continue;
      if (FootprintOverlap(b.map_from_frame.Inverse() * a.map_from_frame, 400, 300) >= o.min_overlap)
        all.insert({a.index, b.index});
    }
  EXPECT_EQ(fast, all);
  EXPECT_GT(fast.size(), 150u);
  // Existing pairs are skipped; the per-frame cap holds.
  o.max_per_frame = 2;
  const auto capped = FindLoopCandidates(poses, 400, 300, position, {{0, 39}}, o);
  std::map<int, int> per_frame;
  for (const LoopCandidate& c : capped) {
    ++per_frame[c.i];
    EXPECT_FALSE(c.i == 0 && c.j == 39);
  }
  for (const auto& kv : per_frame) EXPECT_LE(kv.second, 2);
}

}  // namespace
}  // namespace mgps

namespace mgps {
namespace {

TEST(SequencePieces, LargestFirstUnmatchedAlone) {
  Capture capture;
  for (int k = 0; k < 7; ++k) {
    FrameRecord f;
    f.index = 10 + k;
    capture.frames.push_back(f);
  }
  auto pair = [](FrameId i, FrameId j) {
    FramePair p;
    p.i = i;
    p.j = j;
    return p;
  };
  // 10-11, 12-13-14-15 (the largest), 16 alone; a pair naming a frame not in the capture is ignored.
  const std::vector<FramePair> pairs = {pair(10, 11), pair(12, 13), pair(13, 14), pair(15, 14), pair(16, 99)};
  int count = 0;
  const std::vector<int> piece = SequencePieces(capture, pairs, &count);
  EXPECT_EQ(count, 3);
  EXPECT_EQ(piece, (std::vector<int>{1, 1, 0, 0, 0, 0, 2}));
}

}  // namespace
}  // namespace mgps
