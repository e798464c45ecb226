// Pairs and pose-table files (round trip, corrupt input), the match graph, footprint overlap,
// the spatial index of loop candidates (against all pairs), the bridge check and the place test.
#include <algorithm>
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
#include "tests/test_util.h"

namespace mgps {
namespace {
namespace fs = std::filesystem;

std::string TempDir(const std::string& name) {
  return ::mgps::testing::FreshTempDir("mapping_" + name).string();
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
  f.overruled = {{4, 5}, {8, 9}};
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
  EXPECT_EQ(g.overruled, f.overruled);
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

namespace mgps {
namespace {

FramePair Edge(FrameId i, FrameId j, const Rigid2& j_from_i = Rigid2(), int inliers = 30) {
  FramePair p = MakePair(i, j, j_from_i, inliers);
  return p;
}

std::vector<const FramePair*> Pointers(const std::vector<FramePair>& pairs) {
  std::vector<const FramePair*> out;
  for (const FramePair& p : pairs) out.push_back(&p);
  return out;
}

TEST(FindBridges, EdgesNoCycleChecksAndThePiecesBetweenThem) {
  // Triangle 0-1-2, bridge 2-3, triangle 3-4-5, bridge 5-6 (a frame hanging by one pair), 7 alone.
  const std::vector<FrameId> frames = {0, 1, 2, 3, 4, 5, 6, 7};
  const std::vector<FramePair> pairs = {Edge(0, 1), Edge(1, 2), Edge(2, 0), Edge(2, 3),
                                        Edge(3, 4), Edge(4, 5), Edge(5, 3), Edge(5, 6)};
  const MatchGraph graph = MatchGraph::Build(frames, Pointers(pairs));
  const std::vector<size_t> bridges = FindBridges(graph);
  ASSERT_EQ(bridges.size(), 2u);
  EXPECT_EQ(graph.edges[bridges[0]]->i, 2);
  EXPECT_EQ(graph.edges[bridges[0]]->j, 3);
  EXPECT_EQ(graph.edges[bridges[1]]->i, 5);
  EXPECT_EQ(graph.edges[bridges[1]]->j, 6);
  int count = 0;
  const std::vector<int> piece = TwoEdgeConnectedPieces(graph, bridges, &count);
  EXPECT_EQ(count, 4);
  EXPECT_EQ(piece[0], piece[1]);
  EXPECT_EQ(piece[1], piece[2]);
  EXPECT_EQ(piece[3], piece[4]);
  EXPECT_EQ(piece[4], piece[5]);
  EXPECT_NE(piece[2], piece[3]);
  EXPECT_NE(piece[5], piece[6]);
  EXPECT_EQ(piece[7], 3);  // the frame without a pair comes last
  // A long path (deeper than any recursion would take) is all bridges.
  std::vector<FrameId> path;
  std::vector<FramePair> steps;
  for (int k = 0; k < 200000; ++k) path.push_back(k);
  for (int k = 0; k + 1 < 200000; ++k) steps.push_back(Edge(k, k + 1));
  EXPECT_EQ(FindBridges(MatchGraph::Build(path, Pointers(steps))).size(), steps.size());
}

// Two rows of five 640x480 frames 300 px apart, the rows 400 px apart; each row holds together
// by pairs two apart. The rows meet only by the sequential pair 4-5.
struct TwoRows {
  Capture capture;
  std::vector<Rigid2> map_from;
  std::vector<FramePair> base;
  TwoRows() {
    for (int k = 0; k < 10; ++k) {
      FrameRecord f;
      f.index = k;
      capture.frames.push_back(f);
      map_from.push_back(k < 5 ? Rigid2(0.0, 300.0 * k, 0.0) : Rigid2(0.0, 300.0 * (9 - k), 400.0));
    }
    for (int k = 0; k < 9; ++k)
      if (k != 4) base.push_back(Truth(k, k + 1));
    for (int k : {0, 1, 2, 5, 6, 7}) base.push_back(Truth(k, k + 2));
  }
  FramePair Truth(FrameId i, FrameId j, const Eigen::Vector2d& error = Eigen::Vector2d::Zero()) const {
    Rigid2 j_from_i = map_from[j].Inverse() * map_from[i];
    j_from_i.t += error;
    return Edge(i, j, j_from_i);
  }
};

TEST(CheckBridges, PairsAcrossAWrongBridgeOverruleIt) {
  TwoRows rows;
  // The bridge says frame 5 lies 500 px off where it is (a match on a repeated pattern).
  rows.base.push_back(rows.Truth(4, 5, Eigen::Vector2d(500, 0)));
  const std::vector<FramePair> joining = {rows.Truth(0, 9), rows.Truth(1, 8), rows.Truth(2, 7)};
  const BridgeCheck check = CheckBridges(rows.capture, Pointers(rows.base), Pointers(joining), 640, 480, 60.0, 0.09);
  EXPECT_EQ(check.checked, 1u);
  ASSERT_EQ(check.overruled.size(), 1u);
  EXPECT_EQ(check.overruled[0], std::make_pair(FrameId(4), FrameId(5)));
  EXPECT_TRUE(check.rejected.empty());
}

TEST(CheckBridges, InAChainOfBridgesTheWeakestGoes) {
  // Row B without its pairs two apart: 5-6-7-8-9 is a chain, every pair of it a bridge, and
  // every joining pair crosses several of them.
  TwoRows rows;
  rows.base.erase(std::remove_if(rows.base.begin(), rows.base.end(), [](const FramePair& p) { return p.i >= 5 && p.j == p.i + 2; }),
                  rows.base.end());
  FramePair wrong = rows.Truth(4, 5, Eigen::Vector2d(0, 400));
  wrong.correspondences.resize(16);
  rows.base.push_back(wrong);
  const std::vector<FramePair> joining = {rows.Truth(0, 9), rows.Truth(1, 8), rows.Truth(2, 7)};
  const BridgeCheck check = CheckBridges(rows.capture, Pointers(rows.base), Pointers(joining), 640, 480, 60.0, 0.09);
  EXPECT_GE(check.checked, 4u);
  ASSERT_EQ(check.overruled.size(), 1u);
  EXPECT_EQ(check.overruled[0], std::make_pair(FrameId(4), FrameId(5)));
  EXPECT_TRUE(check.rejected.empty()) << "side j moved where the pairs put it, so all of them agree";
}

TEST(CheckBridges, ARightBridgeStandsAndTheWrongPairGoes) {
  TwoRows rows;
  rows.base.push_back(rows.Truth(4, 5));
  const std::vector<FramePair> joining = {rows.Truth(0, 9), rows.Truth(1, 8, Eigen::Vector2d(0, 300)),
                                          rows.Truth(2, 7, Eigen::Vector2d(10, -5))};
  const BridgeCheck check = CheckBridges(rows.capture, Pointers(rows.base), Pointers(joining), 640, 480, 60.0, 0.09);
  EXPECT_EQ(check.checked, 1u);
  EXPECT_TRUE(check.overruled.empty());
  EXPECT_EQ(check.rejected, std::vector<size_t>{1});
}

TEST(CheckBridges, OnePairAgainstTheBridgeIsATieTheBridgeKeeps) {
  TwoRows rows;
  rows.base.push_back(rows.Truth(4, 5, Eigen::Vector2d(500, 0)));
  const std::vector<FramePair> joining = {rows.Truth(0, 9)};
  const BridgeCheck check = CheckBridges(rows.capture, Pointers(rows.base), Pointers(joining), 640, 480, 60.0, 0.09);
  EXPECT_TRUE(check.overruled.empty());
  EXPECT_EQ(check.rejected, std::vector<size_t>{0});
  // Inside a piece that holds together nothing is judged, even a wrong pair.
  const std::vector<FramePair> inside = {rows.Truth(0, 3, Eigen::Vector2d(200, 0))};
  EXPECT_TRUE(CheckBridges(rows.capture, Pointers(rows.base), Pointers(inside), 640, 480, 60.0, 0.09).rejected.empty());
}

// A frame 10 between the rows, truly at (-300, 200) where it overlaps frames 0 and 9 (0.31 of a
// frame each); a copy of its content at (750, 200), where it overlaps frames 2, 3, 6 and 7 (0.45
// each) and 1 and 8 (0.17 each).
struct RowsWithACopy : TwoRows {
  Rigid2 truth = Rigid2(0.0, -300.0, 200.0);
  Rigid2 copy = Rigid2(0.0, 750.0, 200.0);
  RowsWithACopy() {
    FrameRecord f;
    f.index = 10;
    capture.frames.push_back(f);
    // The rows hold together: the sequential pair 4-5 is right.
    base.push_back(Truth(4, 5));
  }
  FramePair At(const Rigid2& map_from_10, FrameId g, int inliers) const {
    return Edge(std::min<FrameId>(10, g), std::max<FrameId>(10, g),
                g < 10 ? map_from_10.Inverse() * map_from[g] : map_from[g].Inverse() * map_from_10, inliers);
  }
};

TEST(JudgePlaces, ThePlaceThatExplainsItsOverlapWinsOverMoreInliersOnACopy) {
  RowsWithACopy rows;
  // On the copy: 130 inliers from three frames, frame 6 there does not match.
  std::vector<FramePair> pairs = rows.base;
  const size_t first = pairs.size();
  pairs.push_back(rows.At(rows.copy, 2, 50));
  pairs.push_back(rows.At(rows.copy, 3, 40));
  pairs.push_back(rows.At(rows.copy, 7, 40));
  // At the truth: 90 inliers from the two frames that overlap it.
  pairs.push_back(rows.At(rows.truth, 0, 45));
  pairs.push_back(rows.At(rows.truth, 9, 45));
  const PlaceVerdict v = JudgePlaces(rows.capture, Pointers(pairs), {10}, 640, 480, 60.0, 0.09, 1.5);
  EXPECT_EQ(v.contested, std::vector<FrameId>{10});
  EXPECT_EQ(v.moved, std::vector<FrameId>{10}) << "its strongest pair (50 inliers) was on the copy";
  EXPECT_EQ(v.rejected, (std::vector<size_t>{first, first + 1, first + 2}));
  // The same pairs with the copy's inliers doubled: a closer call than min_lead keeps them all.
  for (size_t k = first; k < first + 3; ++k) pairs[k] = rows.At(rows.copy, pairs[k].i == 10 ? pairs[k].j : pairs[k].i, 100);
  const PlaceVerdict close = JudgePlaces(rows.capture, Pointers(pairs), {10}, 640, 480, 60.0, 0.09, 1.5);
  EXPECT_EQ(close.contested, std::vector<FrameId>{10});
  EXPECT_TRUE(close.rejected.empty());
}

TEST(JudgePlaces, AFrameWhosePairsAgreeIsNotContested) {
  RowsWithACopy rows;
  std::vector<FramePair> pairs = rows.base;
  pairs.push_back(rows.At(rows.truth, 0, 45));
  FramePair near = rows.At(rows.truth, 9, 45);
  near.j_from_i.t += Eigen::Vector2d(20, -10);  // within 60 px: the same place
  pairs.push_back(near);
  const PlaceVerdict v = JudgePlaces(rows.capture, Pointers(pairs), {10, 3}, 640, 480, 60.0, 0.09, 1.5);
  EXPECT_TRUE(v.contested.empty());
  EXPECT_TRUE(v.rejected.empty());
  // The pairs of the rows themselves agree too: judging every frame rejects nothing.
  std::vector<FrameId> all;
  for (int k = 0; k <= 10; ++k) all.push_back(k);
  EXPECT_TRUE(JudgePlaces(rows.capture, Pointers(pairs), all, 640, 480, 60.0, 0.09, 1.5).rejected.empty());
}

TEST(RelaxPoses, SpreadsTheLoopsOverADriftingChain) {
  TwoRows rows;
  rows.base.push_back(rows.Truth(4, 5));
  // Chained poses that drift along the sequence: 4 px and 0.002 rad more per frame.
  std::vector<FramePose> chained;
  for (int k = 0; k < 10; ++k) {
    FramePose p;
    p.index = k;
    p.component = 0;
    p.map_from_frame = Rigid2(0.002 * k, 4.0 * k, -3.0 * k) * rows.map_from[k];
    chained.push_back(p);
  }
  FramePose lone;  // a frame no pair touches keeps its pose
  lone.index = 10;
  lone.map_from_frame = Rigid2(0.3, 5000, 5000);
  chained.push_back(lone);
  const std::vector<FramePose> relaxed = RelaxPoses(chained, Pointers(rows.base));
  ASSERT_EQ(relaxed.size(), chained.size());
  double chained_worst = 0;
  for (int k = 0; k < 10; ++k) {
    const Eigen::Vector2d c(319.5, 239.5);
    chained_worst = std::max(chained_worst, (chained[k].map_from_frame * c - rows.map_from[k] * c).norm());
    EXPECT_LT((relaxed[k].map_from_frame * c - rows.map_from[k] * c).norm(), 1e-6) << k;
    EXPECT_NEAR(relaxed[k].map_from_frame.theta, rows.map_from[k].theta, 1e-9) << k;
  }
  EXPECT_GT(chained_worst, 25.0);
  EXPECT_EQ(relaxed[0].map_from_frame.t, chained[0].map_from_frame.t) << "the gauge frame stays";
  EXPECT_EQ(relaxed[10].map_from_frame.t, lone.map_from_frame.t);
  EXPECT_EQ(relaxed[10].map_from_frame.theta, lone.map_from_frame.theta);
}

}  // namespace
}  // namespace mgps
