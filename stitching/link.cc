#include "stitching/link.h"

#include "datasets/work_dir.h"
#include "mapping/frame_matcher.h"
#include "mapping/match_stage.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <map>
#include <set>
#include <sstream>
#include <unordered_map>

#include <opencv2/imgproc.hpp>

#include "core/binary_io.h"
#include "core/image_io.h"
#include "core/log.h"
#include "core/options.h"
#include "core/error.h"
#include "core/rigid_fit.h"
#include "core/stats.h"
#include "datasets/trajectory.h"
#include "mapping/frame_matcher.h"
#include "mapping/match_graph.h"
#include "mapping/match_stage.h"
#include "stitching/optimize_stage.h"

namespace mgps {
namespace fs = std::filesystem;

bool LinkOptions::Check() const { return bundle.Check(); }

bool LinkStageOptions::Check() const {
  if (capture.empty() || work.empty()) return OptionError("link: the capture and work folders are required");
  if (regions < 1) return OptionError("link: regions must be >= 1");
  return link.Check();
}

void WritePosesTum(const std::string& path, const Capture& capture, const std::vector<FramePose>& poses, int map) {
  const std::unordered_map<FrameId, const FrameRecord*> record = capture.FramesById();
  std::vector<TrajectoryPose> trajectory;
  for (const FramePose& p : poses) {
    if (p.component != map) continue;
    auto it = record.find(p.index);
    if (it == record.end()) continue;
    trajectory.push_back(CameraPose(it->second->timestamp_us * 1e-6, p.map_from_frame, capture.info.camera.width,
                                    capture.info.camera.height));
  }
  WriteFileAtomic(path, TumText(trajectory, capture.info.camera.mm_per_px, "mgps link: map " + std::to_string(map)));
}

namespace {

// Where a frame appears: in which piece (a connected part of a region), with which pose in that
// region, and whether the region owns it (its core).
struct Appearance {
  int piece;
  Sim2 region_from_frame;
  bool core;
};

// The pieces of all regions, each frame's appearances in them, and the pairs the regions'
// solves rejected.
struct PieceSet {
  std::unordered_map<FrameId, std::vector<Appearance>> seen;
  std::set<std::pair<FrameId, FrameId>> rejected;
};

PieceSet CollectPieces(const std::vector<RegionPoses>& regions, LinkResult* result) {
  PieceSet set;
  std::map<std::pair<int, int>, int> piece_of;
  for (const RegionPoses& r : regions) {
    for (size_t k = 0; k < r.poses.size(); ++k) {
      const FramePose& p = r.poses[k];
      auto key = std::make_pair(r.region, p.component);
      if (!piece_of.count(key)) {
        piece_of[key] = static_cast<int>(result->pieces.size());
        RegionPiece piece;
        piece.region = r.region;
        piece.part = p.component;
        result->pieces.push_back(piece);
      }
      const int piece = piece_of[key];
      ++result->pieces[piece].frames;
      set.seen[p.index].push_back({piece, p.Similarity(), r.core[k]});
    }
    for (const auto& pr : r.rejected_pairs) set.rejected.insert({pr.first, pr.second});
  }
  return set;
}

// Link "pairs" between pieces, in piece coordinates: the corners and centre of every frame two
// pieces share, and the matches of pairs whose frames lie in different pieces.
std::vector<FramePair> LinkPieces(const Capture& capture, const PieceSet& set, const std::vector<FramePair>& pairs) {
  const double w = capture.info.camera.width, h = capture.info.camera.height;
  const std::vector<Eigen::Vector2d> probe = {{0, 0}, {w - 1, 0}, {w - 1, h - 1}, {0, h - 1},
                                              {(w - 1) / 2, (h - 1) / 2}};
  std::map<std::pair<int, int>, FramePair> links;
  auto link = [&](int a, int b) -> FramePair& {
    FramePair& l = links[{a, b}];
    l.i = a;
    l.j = b;
    return l;
  };
  for (const FrameRecord& f : capture.frames) {
    auto it = set.seen.find(f.index);
    if (it == set.seen.end()) continue;
    const auto& app = it->second;
    for (size_t x = 0; x < app.size(); ++x)
      for (size_t y = x + 1; y < app.size(); ++y) {
        if (app[x].piece == app[y].piece) continue;
        const bool swap = app[x].piece > app[y].piece;
        const Appearance& a = swap ? app[y] : app[x];
        const Appearance& b = swap ? app[x] : app[y];
        FramePair& l = link(a.piece, b.piece);
        for (const Eigen::Vector2d& c : probe)
          l.correspondences.push_back({(a.region_from_frame * c).cast<float>(),
                                       (b.region_from_frame * c).cast<float>()});
      }
  }
  for (const FramePair& p : pairs) {
    if (set.rejected.count({p.i, p.j})) continue;
    auto si = set.seen.find(p.i), sj = set.seen.find(p.j);
    if (si == set.seen.end() || sj == set.seen.end()) continue;
    bool together = false;
    for (const Appearance& a : si->second)
      for (const Appearance& b : sj->second) together |= a.piece == b.piece;
    if (together) continue;
    Appearance a = si->second[0], b = sj->second[0];
    const bool swap = a.piece > b.piece;
    if (swap) std::swap(a, b);
    FramePair& l = link(a.piece, b.piece);
    for (const Correspondence& c : p.correspondences) {
      const Eigen::Vector2d in_a = swap ? c.in_j.cast<double>() : c.in_i.cast<double>();
      const Eigen::Vector2d in_b = swap ? c.in_i.cast<double>() : c.in_j.cast<double>();
      l.correspondences.push_back({(a.region_from_frame * in_a).cast<float>(),
                                   (b.region_from_frame * in_b).cast<float>()});
    }
  }
  std::vector<FramePair> link_list;
  for (auto& kv : links) link_list.push_back(std::move(kv.second));
  return link_list;
}

// map_from_region of every piece: chained over the links first (region frames differ by whole
// sweeps), then one bundle over the pieces; the largest piece of each linked group is the gauge.
// Each region normalized its own scale (mean over its frames), so pieces get a scale too.
BundleResult SolvePieces(size_t num_pieces, std::vector<FramePair>* link_list, const LinkOptions& options) {
  BundleSetup setup;
  for (size_t k = 0; k < num_pieces; ++k) setup.initial[static_cast<int>(k)] = Rigid2::Identity();
  for (const FramePair& l : *link_list) setup.pairs.push_back(&l);
  std::vector<FrameId> nodes;
  for (size_t k = 0; k < num_pieces; ++k) nodes.push_back(static_cast<int>(k));
  for (FramePair& l : *link_list) {
    std::vector<Eigen::Vector2d> src, dst;
    for (const Correspondence& c : l.correspondences) {
      src.push_back(c.in_i.cast<double>());
      dst.push_back(c.in_j.cast<double>());
    }
    l.j_from_i = FitRigid2(src, dst);  // piece_j_from_piece_i
  }
  const MatchGraph graph = MatchGraph::Build(nodes, setup.pairs);
  for (const FramePose& p : ChainPoses(graph)) setup.initial[p.index] = p.map_from_frame;
  return SolveBundle(setup, options.bundle);
}

// The group (future map) of every piece: the linked parts of the solve, plus every unlinked
// piece on its own; sets each piece's map_from_region.
std::vector<int> GroupPieces(const BundleResult& solved, LinkResult* result, int* groups) {
  std::vector<int> group(result->pieces.size(), -1);
  *groups = 0;
  std::map<int, int> group_of_part;
  for (size_t k = 0; k < result->pieces.size(); ++k) {
    auto it = solved.part.find(static_cast<int>(k));
    if (it != solved.part.end()) {
      if (!group_of_part.count(it->second)) group_of_part[it->second] = (*groups)++;
      group[k] = group_of_part[it->second];
      const Rigid2& r = solved.poses.at(static_cast<int>(k));
      result->pieces[k].map_from_region = Sim2(solved.scales.at(static_cast<int>(k)), r.theta, r.t);
    } else {
      group[k] = (*groups)++;
      result->pieces[k].map_from_region = Sim2();
    }
  }
  return group;
}

// Global poses from the owning region (core), else the first region that has the frame; maps
// numbered by frame count (0 = largest). Frames in no region are unposed.
std::vector<FramePose> GlobalPoses(const Capture& capture, const PieceSet& set, const std::vector<int>& group,
                                   int groups, LinkResult* result) {
  std::vector<size_t> group_size(groups, 0);
  std::vector<FramePose> poses;
  for (const FrameRecord& f : capture.frames) {
    auto it = set.seen.find(f.index);
    if (it == set.seen.end()) {
      result->unposed.push_back(f.index);
      continue;
    }
    const Appearance* use = &it->second[0];
    for (const Appearance& a : it->second)
      if (a.core) use = &a;
    FramePose p;
    p.index = f.index;
    const Sim2 s = result->pieces[use->piece].map_from_region * use->region_from_frame;
    p.map_from_frame = s.ToRigid();
    p.scale = s.scale;
    p.component = group[use->piece];
    p.region = result->pieces[use->piece].region;
    ++group_size[p.component];
    poses.push_back(p);
  }
  std::vector<int> order(groups);
  for (int g = 0; g < groups; ++g) order[g] = g;
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return group_size[a] > group_size[b]; });
  std::vector<int> map_of_group(groups);
  for (int m = 0; m < groups; ++m) map_of_group[order[m]] = m;
  result->map_sizes.assign(groups, 0);
  for (FramePose& p : poses) {
    p.component = map_of_group[p.component];
    ++result->map_sizes[p.component];
  }
  while (!result->map_sizes.empty() && result->map_sizes.back() == 0) result->map_sizes.pop_back();
  for (size_t k = 0; k < result->pieces.size(); ++k) result->pieces[k].map = map_of_group[group[k]];
  return poses;
}

// Per-frame RMS residual of its kept correspondences in the global map (-1 when it has none).
void FrameResiduals(const std::vector<FramePair>& pairs, const PieceSet& set, std::vector<FramePose>* poses) {
  std::unordered_map<FrameId, size_t> at;
  for (size_t k = 0; k < poses->size(); ++k) at[(*poses)[k].index] = k;
  std::vector<double> sum2(poses->size(), 0.0);
  std::vector<size_t> count(poses->size(), 0);
  for (const FramePair& p : pairs) {
    if (set.rejected.count({p.i, p.j})) continue;
    auto a = at.find(p.i), b = at.find(p.j);
    if (a == at.end() || b == at.end()) continue;
    const FramePose& pa = (*poses)[a->second];
    const FramePose& pb = (*poses)[b->second];
    if (pa.component != pb.component) continue;
    for (const Correspondence& c : p.correspondences) {
      const double e2 = (pa.Similarity() * c.in_i.cast<double>() - pb.Similarity() * c.in_j.cast<double>()).squaredNorm();
      sum2[a->second] += e2;
      sum2[b->second] += e2;
      ++count[a->second];
      ++count[b->second];
    }
  }
  for (size_t k = 0; k < poses->size(); ++k) (*poses)[k].residual = count[k] ? std::sqrt(sum2[k] / count[k]) : -1.0;
}

}  // namespace

LinkResult LinkRegions(const Capture& capture, const std::vector<RegionPoses>& regions,
                       const std::vector<FramePair>& pairs, const LinkOptions& options) {
  if (!options.Check()) throw UsageError("link: invalid options (see message above)");
  const auto start = std::chrono::steady_clock::now();
  LinkResult result;
  const PieceSet set = CollectPieces(regions, &result);
  std::vector<FramePair> link_list = LinkPieces(capture, set, pairs);
  result.links = static_cast<int>(link_list.size());
  const BundleResult solved = SolvePieces(result.pieces.size(), &link_list, options);
  int groups = 0;
  const std::vector<int> group = GroupPieces(solved, &result, &groups);
  std::vector<FramePose> poses = GlobalPoses(capture, set, group, groups, &result);
  FrameResiduals(pairs, set, &poses);
  result.poses = std::move(poses);
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return result;
}

void WriteMicroGpsDatabase(const std::string& path, const Capture& capture,
                           const std::vector<FramePose>& poses, int map) {
  const std::unordered_map<FrameId, const FrameRecord*> record = capture.FramesById();
  std::ostringstream t;
  char line[512];
  for (const FramePose& p : poses) {
    if (p.component != map) continue;
    const Eigen::Matrix3d m = p.Similarity().ToMatrix();
    t << record.at(p.index)->file << "\n";
    std::snprintf(line, sizeof(line), "%.9f %.9f %.6f %.9f %.9f %.6f %.1f %.1f %.1f\n", m(0, 0),
                  m(0, 1), m(0, 2), m(1, 0), m(1, 1), m(1, 2), m(2, 0), m(2, 1), m(2, 2));
    t << line;
  }
  WriteFileAtomic(path, t.str());
}

double FrameSharpness(const cv::Mat& gray) {
  cv::Mat half, lap;
  cv::pyrDown(gray, half);
  half.convertTo(half, CV_32F);
  cv::Laplacian(half, lap, CV_32F);
  const double mean = cv::mean(half)[0];
  const double energy = cv::mean(lap.mul(lap))[0];
  return energy / std::max(mean * mean, 1.0);
}

std::vector<UnposedFrame> ReadUnposedFrames(const std::string& poses_path) {
  std::istringstream in(ReadFileBytes(poses_path));
  std::vector<UnposedFrame> out;
  std::string line;
  const std::string tag = "# unposed frame ";
  while (std::getline(in, line)) {
    if (line.rfind(tag, 0) != 0) continue;
    const size_t colon = line.find(':', tag.size());
    if (colon == std::string::npos) continue;
    UnposedFrame f;
    try {
      f.index = std::stoi(line.substr(tag.size(), colon - tag.size()));
    } catch (const std::exception&) {
      throw FileError(poses_path, "malformed comment '" + line + "'");
    }
    f.reason = line.substr(std::min(line.size(), colon + 2));
    out.push_back(std::move(f));
  }
  return out;
}

LinkStageSummary RunLinkStage(const LinkStageOptions& stage, const StageProgress&) {
  if (!stage.Check()) throw UsageError("link: invalid options (see message above)");
  const Capture capture = ReadCapture(stage.capture);
  const std::string& work_dir = stage.work;
  const int num_regions = stage.regions;
  const LinkOptions& options = stage.link;
  std::vector<RegionPoses> regions;
  for (int r = 0; r < num_regions; ++r) {
    const std::string path = WorkDir(work_dir).RegionPoses(r);
    regions.push_back(ReadRegionPoses(path));
    if (regions.back().num_regions != num_regions || regions.back().region != r)
      throw FileError(path, "written for region " + std::to_string(regions.back().region) + " of " +
                                std::to_string(regions.back().num_regions) + ", expected " +
                                std::to_string(r) + " of " + std::to_string(num_regions) +
                                " (rerun mgps optimize with the same --regions)");
  }
  const std::vector<FramePair> pairs = LoadAllPairs(work_dir, stage.use_loops);
  LinkStageSummary r;
  static_cast<LinkResult&>(r) = LinkRegions(capture, regions, pairs, options);
  std::vector<std::string> comment = {
      "mgps link: map_from_frame per frame, map pixels (" + std::to_string(capture.info.camera.mm_per_px) +
          " mm/px); component = map (0 = largest), region = owner region, residual = RMS px",
      "maps: " + std::to_string(r.map_sizes.size()) + ", unposed frames: " + std::to_string(r.unposed.size())};
  // Why each unposed frame stayed apart: a frame with fewer keypoints than a pair needs inliers
  // cannot be matched at all (no texture, a blank or covered frame).
  const std::unordered_map<FrameId, const FrameRecord*> record = capture.FramesById();
  const int needed = FrameMatchOptions().min_inliers;
  // The capture's typical sharpness, from up to 31 frames spread over it (only if some frame
  // with texture has no pose).
  double typical = 0;
  auto sharpness_typical = [&]() {
    if (typical > 0) return typical;
    std::vector<double> s;
    const size_t n = capture.frames.size(), step = std::max<size_t>(1, n / 31);
    for (size_t k = 0; k < n; k += step) s.push_back(FrameSharpness(ReadGrayImage(capture.ImagePath(capture.frames[k]))));
    typical = std::max(UpperMedian(std::move(s)), 1e-12);
    return typical;
  };
  for (FrameId id : r.unposed) {
    const FrameRecord& f = *record.at(id);
    const size_t n = LoadFrameFeatures(work_dir, f).size();
    const bool few = static_cast<int>(n) < needed;
    r.unposed_few_keypoints += few;
    std::string reason;
    if (few) {
      reason = "too few keypoints (" + std::to_string(n) + " < " + std::to_string(needed) + ", the fewest inliers a pair needs)";
    } else {
      const double ratio = FrameSharpness(ReadGrayImage(capture.ImagePath(f))) / sharpness_typical();
      if (ratio < 0.5) {
        ++r.unposed_blurred;
        reason = "blurred (sharpness " + FormatFixed(ratio, 2) + " of the capture's median, " + std::to_string(n) +
                 " keypoints)";
      } else {
        reason = "no verified pair (" + std::to_string(n) + " keypoints): no overlap found";
      }
    }
    r.unposed_reason.push_back(reason);
    comment.push_back("unposed frame " + std::to_string(id) + ": " + reason);
  }
  WritePoseTable(WorkDir(work_dir).Poses(), r.poses, comment);
  WriteMicroGpsDatabase(WorkDir(work_dir).MicroGpsDatabase(), capture, r.poses, 0);
  if (options.tum) WritePosesTum(WorkDir(work_dir).PosesTum(), capture, r.poses);
  r.mm_per_px = capture.info.camera.mm_per_px;
  r.has_truth = capture.HasTruth();
  if (r.has_truth) r.ate = ComputeCaptureAte(capture, r.poses, 0);
  return r;
}

}  // namespace mgps
