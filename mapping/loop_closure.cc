#include "mapping/loop_closure.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <map>
#include <set>
#include <sstream>

#include <opencv2/core/utility.hpp>

#include "core/binary_io.h"
#include "core/error.h"
#include "core/options.h"
#include "core/parallel.h"
#include "core/pose_error.h"
#include "datasets/work_dir.h"
#include "mapping/appearance.h"
#include "mapping/match_graph.h"
#include "mapping/match_stage.h"

namespace mgps {

bool LoopCandidateOptions::Check() const {
  if (min_sequence_gap < 1) return OptionError("loops: min-sequence-gap must be >= 1");
  if (!(min_overlap > 0 && min_overlap <= 1)) return OptionError("loops: min-overlap must be in (0, 1]");
  if (max_per_frame < 0) return OptionError("loops: max-per-frame must be >= 0");
  return true;
}

bool LoopStageOptions::Check() const {
  if (capture.empty() || work.empty()) return OptionError("loops: the capture and work folders are required");
  if (!(max_deviation_px > 0) || !(max_deviation_deg > 0))
    return OptionError("loops: max-deviation-px and max-deviation-deg must be positive");
  if (threads < 0) return OptionError("loops: threads must be >= 0");
  if (max_rounds < 1) return OptionError("loops: max-rounds must be >= 1");
  if (!frames.CheckWithMerge("loops", merge, "match one chunk's candidates")) return false;
  return candidates.Check() && appearance.Check() && places.Check() && pair.Check();
}

bool PlaceTestOptions::Check() const {
  if (!(weak_density > 0 && weak_density < 1)) return OptionError("loops: place-weak-density must be in (0, 1)");
  if (max_per_frame < 1) return OptionError("loops: place-max-per-frame must be >= 1");
  if (!(min_lead >= 1)) return OptionError("loops: place-min-lead must be >= 1");
  return true;
}

FootprintIndex::FootprintIndex(double cell) : cell_(cell) {}

void FootprintIndex::Insert(int item, const Eigen::Vector2d& centre) {
  const int64_t gx = static_cast<int64_t>(std::floor(centre.x() / cell_));
  const int64_t gy = static_cast<int64_t>(std::floor(centre.y() / cell_));
  cells_[Key(gx, gy)].emplace_back(item, centre);
}

std::vector<int> FootprintIndex::Near(const Eigen::Vector2d& centre, double radius) const {
  std::vector<int> out;
  const int64_t r = static_cast<int64_t>(std::ceil(radius / cell_));
  const int64_t gx = static_cast<int64_t>(std::floor(centre.x() / cell_));
  const int64_t gy = static_cast<int64_t>(std::floor(centre.y() / cell_));
  for (int64_t dx = -r; dx <= r; ++dx) {
    for (int64_t dy = -r; dy <= r; ++dy) {
      auto it = cells_.find(Key(gx + dx, gy + dy));
      if (it == cells_.end()) continue;
      for (const auto& e : it->second)
        if ((e.second - centre).norm() <= radius) out.push_back(e.first);
    }
  }
  return out;
}

std::vector<LoopCandidate> FindLoopCandidates(const std::vector<FramePose>& poses, int width,
                                              int height,
                                              const std::unordered_map<FrameId, int>& sequence_position,
                                              const std::vector<std::pair<FrameId, FrameId>>& existing,
                                              const LoopCandidateOptions& options) {
  const double diag = std::hypot(width, height);
  const Eigen::Vector2d c((width - 1) * 0.5, (height - 1) * 0.5);
  FootprintIndex index(diag);
  for (size_t k = 0; k < poses.size(); ++k) index.Insert(static_cast<int>(k), poses[k].map_from_frame * c);
  std::set<std::pair<FrameId, FrameId>> known;
  for (const auto& e : existing) known.insert({std::min(e.first, e.second), std::max(e.first, e.second)});
  std::vector<LoopCandidate> out;
  for (size_t a = 0; a < poses.size(); ++a) {
    const FramePose& pa = poses[a];
    const int seq_a = sequence_position.at(pa.index);
    std::vector<LoopCandidate> mine;
    for (int b : index.Near(pa.map_from_frame * c, diag)) {
      const FramePose& pb = poses[b];
      if (pb.component != pa.component) continue;
      const int seq_b = sequence_position.at(pb.index);
      if (seq_b - seq_a < options.min_sequence_gap) continue;  // also keeps each pair once (a < b)
      if (known.count({std::min(pa.index, pb.index), std::max(pa.index, pb.index)})) continue;
      LoopCandidate cand;
      cand.i = pa.index;
      cand.j = pb.index;
      cand.predicted_j_from_i = pb.map_from_frame.Inverse() * pa.map_from_frame;
      cand.overlap = FootprintOverlap(cand.predicted_j_from_i, width, height);
      if (cand.overlap >= options.min_overlap) mine.push_back(cand);
    }
    std::sort(mine.begin(), mine.end(), [](const LoopCandidate& x, const LoopCandidate& y) {
      if (x.overlap != y.overlap) return x.overlap > y.overlap;
      return x.j < y.j;
    });
    if (options.max_per_frame > 0 && static_cast<int>(mine.size()) > options.max_per_frame)
      mine.resize(options.max_per_frame);
    out.insert(out.end(), mine.begin(), mine.end());
  }
  return out;
}

BridgeCheck CheckBridges(const Capture& capture, const std::vector<const FramePair*>& base,
                         const std::vector<const FramePair*>& joining, int width, int height,
                         double max_deviation_px, double max_deviation_rad) {
  BridgeCheck out;
  std::vector<FrameId> frames;
  for (const FrameRecord& f : capture.frames) frames.push_back(f.index);
  const MatchGraph graph = MatchGraph::Build(frames, base);
  const std::vector<size_t> bridges = FindBridges(graph);
  int pieces = 0;
  const std::vector<int> piece = TwoEdgeConnectedPieces(graph, bridges, &pieces);
  std::unordered_map<FrameId, FramePose> pose = PoseMap(ChainPoses(graph));
  const Eigen::Vector2d c((width - 1) * 0.5, (height - 1) * 0.5);

  // The bridge tree: pieces joined by the bridges (a forest, one tree per component), rooted,
  // with entry / exit times so that "piece p lies below piece q" is a comparison.
  std::vector<std::vector<std::pair<int, size_t>>> tree(pieces);  // (other piece, bridge)
  for (size_t b : bridges) {
    const int pi = piece[graph.node_of.at(graph.edges[b]->i)], pj = piece[graph.node_of.at(graph.edges[b]->j)];
    tree[pi].emplace_back(pj, b);
    tree[pj].emplace_back(pi, b);
  }
  std::vector<int> parent(pieces, -1), depth(pieces, -1), enter(pieces, 0), leave(pieces, 0);
  std::vector<size_t> up(pieces, 0);  // the bridge to the parent
  int clock = 0;
  for (int root = 0; root < pieces; ++root) {
    if (depth[root] >= 0) continue;
    depth[root] = 0;
    std::vector<std::pair<int, size_t>> stack{{root, 0}};
    enter[root] = clock++;
    while (!stack.empty()) {
      auto& [p, next] = stack.back();
      if (next < tree[p].size()) {
        const auto [q, b] = tree[p][next++];
        if (depth[q] >= 0) continue;
        depth[q] = depth[p] + 1;
        parent[q] = p;
        up[q] = b;
        enter[q] = clock++;
        stack.push_back({q, 0});
      } else {
        leave[p] = clock;
        stack.pop_back();
      }
    }
  }
  // Whether piece p lies in the subtree of piece q.
  auto below = [&](int p, int q) { return enter[q] <= enter[p] && enter[p] < leave[q]; };

  // Each joining pair within one component of `base`: the bridges on its path.
  struct Joining {
    size_t index;
    std::vector<size_t> path;
  };
  std::vector<Joining> judged;
  for (size_t q = 0; q < joining.size(); ++q) {
    const FramePair& p = *joining[q];
    auto ni = graph.node_of.find(p.i), nj = graph.node_of.find(p.j);
    if (ni == graph.node_of.end() || nj == graph.node_of.end()) continue;
    if (graph.component[ni->second] < 0 || graph.component[ni->second] != graph.component[nj->second]) continue;
    int x = piece[ni->second], y = piece[nj->second];
    Joining j{q, {}};
    while (x != y) {
      if (depth[x] < depth[y]) std::swap(x, y);
      j.path.push_back(up[x]);
      x = parent[x];
    }
    if (!j.path.empty()) judged.push_back(std::move(j));
  }
  // The side of bridge b that holds its frame j: the pieces below the deeper end.
  auto on_side_j = [&](size_t b, int p) {
    const int pi = piece[graph.node_of.at(graph.edges[b]->i)], pj = piece[graph.node_of.at(graph.edges[b]->j)];
    const int child = depth[pi] > depth[pj] ? pi : pj;
    return below(p, child) == (child == pj);
  };
  auto piece_of = [&](FrameId f) { return piece[graph.node_of.at(f)]; };
  // The move of bridge b's side j that makes a joining pair hold (identity when it agrees).
  auto correction = [&](size_t b, const FramePair& p) {
    const bool forward = !on_side_j(b, piece_of(p.i));
    const FrameId x = forward ? p.i : p.j, y = forward ? p.j : p.i;
    const Rigid2 y_from_x = forward ? p.j_from_i : p.j_from_i.Inverse();
    return pose.at(x).map_from_frame * y_from_x.Inverse() * pose.at(y).map_from_frame.Inverse();
  };
  auto same = [&](const Rigid2& m1, const Rigid2& m2, const Eigen::Vector2d& at) {
    return (m1 * at - m2 * at).norm() <= max_deviation_px && AngleDistance(m1.theta, m2.theta) <= max_deviation_rad;
  };
  auto agrees = [&](const FramePair& p) {
    const Rigid2 chained = pose.at(p.j).map_from_frame.Inverse() * pose.at(p.i).map_from_frame;
    return (p.j_from_i * c - chained * c).norm() <= max_deviation_px &&
           AngleDistance(p.j_from_i.theta, chained.theta) <= max_deviation_rad;
  };

  // Overrule, one at a time, the bridge that the most pairs agree against beyond those that
  // agree with it; move its side j where they put it, and judge again.
  std::set<size_t> overruled;
  std::set<size_t> checked;
  for (;;) {
    std::map<size_t, std::vector<size_t>> crossing;  // bridge -> positions in `judged`
    for (size_t k = 0; k < judged.size(); ++k)
      for (size_t b : judged[k].path)
        if (!overruled.count(b)) crossing[b].push_back(k);
    size_t best = 0;
    long best_margin = 0;
    Rigid2 best_move;
    for (const auto& [b, list] : crossing) {
      checked.insert(b);
      const Eigen::Vector2d at_j = pose.at(graph.edges[b]->j).map_from_frame * c;
      // Votes weigh by inliers: a pair of 15 on a repeated pattern counts less than one of 55.
      long support = graph.edges[b]->inliers();
      std::vector<std::pair<size_t, Rigid2>> against;
      for (size_t k : list) {
        const FramePair& p = *joining[judged[k].index];
        if (agrees(p)) support += p.inliers();
        else against.emplace_back(k, correction(b, p));
      }
      for (const auto& seed : against) {
        long rival = 0;
        for (const auto& e : against)
          if (same(e.second, seed.second, at_j)) rival += joining[judged[e.first].index]->inliers();
        const long margin = rival - support;
        // Bridges in a chain share their crossing pairs; of those with the same lead the weakest goes.
        const bool better = margin > best_margin ||
                            (margin == best_margin && margin > 0 && graph.edges[b]->inliers() < graph.edges[best]->inliers());
        if (better) best = b, best_margin = margin, best_move = seed.second;
      }
    }
    if (best_margin <= 0) break;
    overruled.insert(best);
    out.overruled.emplace_back(graph.edges[best]->i, graph.edges[best]->j);
    for (auto& [f, fp] : pose) {
      auto n = graph.node_of.find(f);
      if (n != graph.node_of.end() && graph.component[n->second] >= 0 && on_side_j(best, piece[n->second]) &&
          graph.component[n->second] == graph.component[graph.node_of.at(graph.edges[best]->j)])
        fp.map_from_frame = best_move * fp.map_from_frame;
    }
  }
  out.checked = checked.size();
  // What still disagrees with the poses, as the overruled bridges left them, goes.
  for (const Joining& j : judged)
    if (!agrees(*joining[j.index])) out.rejected.push_back(j.index);
  std::sort(out.rejected.begin(), out.rejected.end());
  return out;
}

PlaceVerdict JudgePlaces(const Capture& capture, const std::vector<const FramePair*>& pairs,
                         const std::vector<FrameId>& frames, int width, int height, double max_deviation_px,
                         double max_deviation_rad, double min_lead) {
  PlaceVerdict out;
  std::vector<FrameId> ids;
  for (const FrameRecord& f : capture.frames) ids.push_back(f.index);
  const Eigen::Vector2d c((width - 1) * 0.5, (height - 1) * 0.5);
  const double diag = std::hypot(width, height);
  std::set<size_t> rejected;
  const std::set<FrameId> judged(frames.begin(), frames.end());
  for (const FrameId f : frames) {
    std::vector<const FramePair*> rest;
    std::vector<size_t> mine;
    for (size_t k = 0; k < pairs.size(); ++k) {
      if (rejected.count(k)) continue;
      if (pairs[k]->i == f || pairs[k]->j == f) mine.push_back(k);
      else rest.push_back(pairs[k]);
    }
    if (mine.size() < 2) continue;
    // Where each pair puts f, under the poses chained over the other pairs and relaxed over those
    // that touch no judged frame (chained poses drift along long sweeps and would split one
    // place in two; the judged frames' pairs may contradict each other, and least squares would
    // spread that over their neighbours).
    const MatchGraph graph = MatchGraph::Build(ids, rest);
    std::vector<const FramePair*> firm;
    for (const FramePair* p : rest)
      if (!judged.count(p->i) && !judged.count(p->j)) firm.push_back(p);
    std::vector<FramePose> chained = RelaxPoses(ChainPoses(graph), firm);
    // The other judged frames kept their chained poses: each goes where its strongest pair with
    // a frame the firm pairs hold puts it (sequential pairs first, then by inliers).
    {
      std::unordered_map<FrameId, size_t> at;
      for (size_t k = 0; k < chained.size(); ++k) at[chained[k].index] = k;
      std::set<FrameId> held;
      for (const FramePair* p : firm) held.insert({p->i, p->j});
      std::vector<const FramePair*> links;
      for (const FramePair* p : rest)
        if (held.count(p->i) != held.count(p->j) && at.count(p->i) && at.count(p->j)) links.push_back(p);
      std::stable_sort(links.begin(), links.end(), [](const FramePair* x, const FramePair* y) {
        if ((x->kind == PairKind::kSequential) != (y->kind == PairKind::kSequential)) return x->kind == PairKind::kSequential;
        return x->inliers() > y->inliers();
      });
      std::set<FrameId> placed;
      for (const FramePair* p : links) {
        const bool loose_i = !held.count(p->i);
        const FrameId x = loose_i ? p->i : p->j, y = loose_i ? p->j : p->i;
        if (!placed.insert(x).second) continue;
        const Rigid2& map_from_y = chained[at[y]].map_from_frame;
        chained[at[x]].map_from_frame = loose_i ? map_from_y * p->j_from_i : map_from_y * p->j_from_i.Inverse();
      }
    }
    const std::unordered_map<FrameId, FramePose> pose = PoseMap(chained);
    struct Place {
      Rigid2 map_from_f;
      int component;
      std::vector<size_t> pairs;
      long inliers = 0;
      double score = 0;
    };
    std::vector<Place> places;
    // The place f had before: that of its strongest pair (sequential first, as ChainPoses).
    int before = -1;
    const FramePair* strongest = nullptr;
    for (size_t k : mine) {
      const FramePair& p = *pairs[k];
      const FrameId g = p.i == f ? p.j : p.i;
      auto it = pose.find(g);
      if (it == pose.end()) continue;
      const Rigid2 g_from_f = p.i == f ? p.j_from_i : p.j_from_i.Inverse();
      const Rigid2 map_from_f = it->second.map_from_frame * g_from_f;
      int at = -1;
      for (size_t q = 0; q < places.size() && at < 0; ++q)
        if (places[q].component == it->second.component &&
            (places[q].map_from_f * c - map_from_f * c).norm() <= max_deviation_px &&
            AngleDistance(places[q].map_from_f.theta, map_from_f.theta) <= max_deviation_rad)
          at = static_cast<int>(q);
      if (at < 0) {
        places.push_back({map_from_f, it->second.component, {}, 0, 0.0});
        at = static_cast<int>(places.size()) - 1;
      }
      places[at].pairs.push_back(k);
      places[at].inliers += p.inliers();
      const bool stronger = !strongest || (p.kind == PairKind::kSequential && strongest->kind != PairKind::kSequential) ||
                            (p.kind == strongest->kind && p.inliers() > strongest->inliers());
      if (stronger) strongest = &p, before = at;
    }
    if (places.size() < 2) continue;
    // Score: inliers over the overlap, at the place, with every frame posed in its part.
    for (Place& place : places) {
      double overlap = 0;
      const Eigen::Vector2d at = place.map_from_f * c;
      for (const FramePose& g : chained) {
        if (g.component != place.component || g.index == f) continue;
        if ((g.map_from_frame * c - at).norm() > diag) continue;
        overlap += FootprintOverlap(g.map_from_frame.Inverse() * place.map_from_f, width, height);
      }
      place.score = place.inliers / std::max(overlap, 1e-3);
    }
    bool contested = false, moved = false;
    std::set<int> components;
    for (const Place& place : places) components.insert(place.component);
    for (int comp : components) {
      int best = -1;
      for (size_t q = 0; q < places.size(); ++q)
        if (places[q].component == comp && (best < 0 || places[q].score > places[best].score)) best = static_cast<int>(q);
      for (size_t q = 0; q < places.size(); ++q) {
        if (places[q].component != comp || static_cast<int>(q) == best) continue;
        contested = true;
        if (places[best].score < min_lead * places[q].score) continue;
        for (size_t k : places[q].pairs) rejected.insert(k);
        if (static_cast<int>(q) == before) moved = true;
      }
    }
    if (contested) out.contested.push_back(f);
    if (moved) out.moved.push_back(f);
  }
  out.rejected.assign(rejected.begin(), rejected.end());
  return out;
}

namespace {

std::unordered_map<FrameId, int> CapturePositions(const Capture& capture) {
  std::unordered_map<FrameId, int> position;
  for (size_t k = 0; k < capture.frames.size(); ++k) position[capture.frames[k].index] = static_cast<int>(k);
  return position;
}

double SecondsSince(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

}  // namespace

std::vector<LoopCandidate> FirstRoundCandidates(const Capture& capture, const std::vector<FramePose>& poses,
                                                const PairsFile& sequential, const LoopCandidateOptions& options) {
  const std::unordered_map<FrameId, int> position = CapturePositions(capture);
  for (const FramePose& p : poses)
    if (!position.count(p.index)) throw UsageError("loops: pose of frame " + std::to_string(p.index) + " not in the capture");
  std::vector<std::pair<FrameId, FrameId>> existing;
  for (const FramePair& p : sequential.pairs) existing.emplace_back(p.i, p.j);
  return FindLoopCandidates(poses, capture.info.camera.width, capture.info.camera.height, position, existing, options);
}

LoopStageSummary CloseLoops(const Capture& capture, const std::vector<FramePose>& poses,
                            const PairsFile& sequential, const LoopStageOptions& options,
                            const ProgressCallback& progress, const CandidateMatches* known) {
  if (!options.Check()) throw UsageError("loops: invalid options (see message above)");
  const std::string& work_dir = options.work;
  const auto start = std::chrono::steady_clock::now();
  const int w = capture.info.camera.width, h = capture.info.camera.height;
  std::unordered_map<FrameId, int> position = CapturePositions(capture);
  std::vector<LoopCandidate> candidates = FirstRoundCandidates(capture, poses, sequential, options.candidates);
  std::vector<std::pair<FrameId, FrameId>> existing;
  for (const FramePair& p : sequential.pairs) existing.emplace_back(p.i, p.j);
  for (const LoopCandidate& c : candidates) existing.emplace_back(c.i, c.j);
  std::atomic<size_t> reused{0};

  LoopStageSummary result;
  result.loops.kind = PairKind::kLoop;
  const Eigen::Vector2d c = FrameCentre(w, h);
  // Matches each candidate and checks it against its prediction; adds the verified ones.
  // Candidates from footprint overlap whose match verified but missed the prediction: chained
  // poses drift, so they are checked again against the relaxed poses of later rounds.
  std::vector<FramePair> deviated;
  auto verify = [&](const std::vector<LoopCandidate>& cands, bool keep_deviated) {
    std::vector<std::optional<FramePair>> verified(cands.size()), missed(cands.size());
    {
      const SingleThreadedOpenCv cv_threads;
      ParallelForWithProgress(cands.size(), options.threads, progress, [&](size_t k) {
        const LoopCandidate& cand = cands[k];
        std::optional<FramePair> pair;
        const auto made = known ? known->find({cand.i, cand.j}) : CandidateMatches::const_iterator();
        if (known && made != known->end()) {
          pair = made->second;
          ++reused;
        } else {
          const FeatureSet fi = LoadFrameFeatures(work_dir, capture.frames[position.at(cand.i)]);
          const FeatureSet fj = LoadFrameFeatures(work_dir, capture.frames[position.at(cand.j)]);
          pair = MatchFramePair(cand.i, cand.j, fi, fj, w, h, PairKind::kLoop, options.pair);
        }
        if (pair) {
          const double dev = (pair->j_from_i * c - cand.predicted_j_from_i * c).norm();
          const double turn = AngleDistance(pair->j_from_i.theta, cand.predicted_j_from_i.theta);
          if (dev <= options.max_deviation_px && turn <= options.max_deviation_deg * M_PI / 180.0)
            verified[k] = std::move(pair);
          else if (keep_deviated)
            missed[k] = std::move(pair);
        }
      });
    }
    size_t added = 0;
    for (size_t k = 0; k < cands.size(); ++k) {
      if (verified[k]) {
        result.loops.pairs.push_back(std::move(*verified[k]));
        ++added;
      } else {
        result.loops.failed_candidates.emplace_back(cands[k].i, cands[k].j);
        if (missed[k]) deviated.push_back(std::move(*missed[k]));
      }
    }
    result.candidates += cands.size();
    return added;
  };
  // The deviated pairs that agree with `poses` now join the loop pairs.
  auto recheck = [&](const std::vector<FramePose>& poses) {
    const std::unordered_map<FrameId, FramePose> at = PoseMap(poses);
    std::vector<FramePair> still;
    std::set<std::pair<FrameId, FrameId>> joined;
    for (FramePair& p : deviated) {
      auto a = at.find(p.i), b = at.find(p.j);
      bool ok = a != at.end() && b != at.end() && a->second.component == b->second.component;
      if (ok) {
        const Rigid2 predicted = b->second.map_from_frame.Inverse() * a->second.map_from_frame;
        ok = (p.j_from_i * c - predicted * c).norm() <= options.max_deviation_px &&
             AngleDistance(p.j_from_i.theta, predicted.theta) <= options.max_deviation_deg * M_PI / 180.0;
      }
      if (ok) {
        joined.insert({p.i, p.j});
        result.loops.pairs.push_back(std::move(p));
      } else {
        still.push_back(std::move(p));
      }
    }
    deviated = std::move(still);
    if (!joined.empty()) {
      auto& failed = result.loops.failed_candidates;
      failed.erase(std::remove_if(failed.begin(), failed.end(), [&](const std::pair<FrameId, FrameId>& e) { return joined.count(e) > 0; }),
                   failed.end());
    }
    result.rechecked += joined.size();
    return joined.size();
  };
  // The sequential pairs that still stand (a bridge check may overrule some).
  std::set<std::pair<FrameId, FrameId>> overruled;
  auto standing = [&]() {
    std::vector<const FramePair*> all;
    for (const FramePair& p : sequential.pairs)
      if (!overruled.count({p.i, p.j})) all.push_back(&p);
    for (const FramePair& p : result.loops.pairs) all.push_back(&p);
    return all;
  };
  size_t added = verify(candidates, true);

  // Where the graph falls apart or hangs by a bridge (a gap, a smooth patch, a dropped frame, a
  // pair on a repeated pattern), candidates by appearance join the pieces that hold together.
  const std::vector<const FramePair*> base = standing();
  std::vector<FrameId> ids;
  for (const FrameRecord& f : capture.frames) ids.push_back(f.index);
  const MatchGraph graph = MatchGraph::Build(ids, base);
  int pieces = 0;
  const std::vector<int> piece = TwoEdgeConnectedPieces(graph, FindBridges(graph), &pieces);
  const AppearanceCandidates by_appearance = FindAppearanceCandidates(
      capture, [&](size_t k) { return LoadFrameFeatures(work_dir, capture.frames[k]); }, piece, pieces,
      existing, options.appearance, options.threads);
  for (const LoopCandidate& cand : by_appearance.candidates) existing.emplace_back(cand.i, cand.j);
  result.appearance_candidates = by_appearance.candidates.size();
  result.pieces = by_appearance.pieces;
  result.appearance_queries = by_appearance.queries;
  result.appearance_localized = by_appearance.localized;
  const size_t before = result.loops.pairs.size();
  const size_t by_appearance_added = verify(by_appearance.candidates, false);
  added += by_appearance_added;
  result.appearance_verified = by_appearance_added;
  if (by_appearance_added > 0) {
    // Pairs by appearance are the evidence on the bridges they join across.
    std::vector<const FramePair*> joining;
    for (size_t k = before; k < result.loops.pairs.size(); ++k) joining.push_back(&result.loops.pairs[k]);
    const BridgeCheck check = CheckBridges(capture, base, joining, w, h, options.max_deviation_px,
                                           options.max_deviation_deg * M_PI / 180.0);
    result.bridges_checked = check.checked;
    std::set<std::pair<FrameId, FrameId>> drop;
    for (size_t q : check.rejected) drop.insert({joining[q]->i, joining[q]->j});
    for (const auto& e : check.overruled) {
      drop.insert(e);
      overruled.insert(e);
      result.loops.overruled.push_back(e);
    }
    std::vector<FramePair> kept;
    for (size_t k = 0; k < result.loops.pairs.size(); ++k) {
      FramePair& p = result.loops.pairs[k];
      if (!drop.count({p.i, p.j})) {
        kept.push_back(std::move(p));
      } else {
        if (k >= before) --added, --result.appearance_verified;
        result.loops.failed_candidates.emplace_back(p.i, p.j);
      }
    }
    result.loops.pairs = std::move(kept);
    result.overruled = check.overruled.size();
  }
  result.rounds = 1;
  // Further rounds: candidates from the poses chained over everything verified so far (pieces
  // joined by appearance now lie where they belong), until a round verifies nothing new.
  // With options.relax, the chained poses are relaxed over the pairs (RelaxPoses) first, and the
  // pairs that matched but missed their prediction are checked against them again.
  auto more_rounds = [&](int limit) {
    while (added > 0 && result.rounds < limit) {
      std::vector<FramePose> poses = ChainCapture(capture, standing(), nullptr, /*bridge_gaps=*/true);
      added = 0;
      if (options.relax) {
        poses = RelaxPoses(poses, standing());
        added += recheck(poses);
      }
      candidates = FindLoopCandidates(poses, w, h, position, existing, options.candidates);
      if (candidates.empty() && added == 0) break;
      for (const LoopCandidate& cand : candidates) existing.emplace_back(cand.i, cand.j);
      added += verify(candidates, true);
      ++result.rounds;
    }
  };
  more_rounds(options.max_rounds);

  // Each frame of a weak pair against all places: localized by appearance among the frames it
  // has no pair with; the places its pairs support are judged, the losers' pairs rejected.
  if (options.places.enabled && options.appearance.enabled) {
    const std::vector<const FramePair*> all = standing();
    std::vector<double> density(all.size());
    for (size_t k = 0; k < all.size(); ++k)
      density[k] = all[k]->inliers() / std::max(FootprintOverlap(all[k]->j_from_i, w, h), 1e-3);
    std::vector<double> sorted = density;
    std::sort(sorted.begin(), sorted.end());
    std::set<FrameId> weak;
    if (!sorted.empty()) {
      const double median = sorted[sorted.size() / 2];
      for (size_t k = 0; k < all.size(); ++k)
        if (density[k] < options.places.weak_density * median) weak.insert({all[k]->i, all[k]->j});
    }
    std::vector<size_t> tested;  // positions in capture.frames
    for (size_t k = 0; k < capture.frames.size(); ++k)
      if (weak.count(capture.frames[k].index)) tested.push_back(k);
    result.place_tested = tested.size();
    if (!tested.empty()) {
      std::set<std::pair<FrameId, FrameId>> known;
      for (const auto& e : existing) known.insert({std::min(e.first, e.second), std::max(e.first, e.second)});
      for (const FramePair* p : all) known.insert({std::min(p->i, p->j), std::max(p->i, p->j)});
      auto load = [&](size_t k) { return LoadFrameFeatures(work_dir, capture.frames[k]); };
      const AppearanceIndex index(capture, load, options.appearance, options.threads);
      std::vector<std::vector<LoopCandidate>> found(tested.size());
      ParallelFor(tested.size(), options.threads, [&](size_t q) {
        const size_t k = tested[q];
        const FrameId f = capture.frames[k].index;
        found[q] = index.Propose(k, load(k), [&](size_t m) {
          const FrameId g = capture.frames[m].index;
          return m != k && !known.count({std::min(f, g), std::max(f, g)});
        }, options.places.max_per_frame);
      });
      std::vector<LoopCandidate> cands;
      for (const auto& list : found)
        for (const LoopCandidate& cand : list)
          if (known.insert({cand.i, cand.j}).second) cands.push_back(cand);
      for (const LoopCandidate& cand : cands) existing.emplace_back(cand.i, cand.j);
      result.place_candidates = cands.size();
      const size_t new_pairs = verify(cands, false);
      result.place_verified = new_pairs;
      std::vector<FrameId> judged;
      for (size_t k : tested) judged.push_back(capture.frames[k].index);
      const std::vector<const FramePair*> now = standing();
      const PlaceVerdict verdict = JudgePlaces(capture, now, judged, w, h, options.max_deviation_px,
                                               options.max_deviation_deg * M_PI / 180.0, options.places.min_lead);
      result.place_contested = verdict.contested.size();
      result.place_moved = verdict.moved.size();
      result.place_rejected = verdict.rejected.size();
      std::set<std::pair<FrameId, FrameId>> drop;
      for (size_t q : verdict.rejected) {
        const FramePair& p = *now[q];
        if (p.kind == PairKind::kSequential) {
          overruled.insert({p.i, p.j});
          result.loops.overruled.emplace_back(p.i, p.j);
        } else {
          drop.insert({p.i, p.j});
        }
      }
      if (!drop.empty()) {
        std::vector<FramePair> kept;
        for (FramePair& p : result.loops.pairs) {
          if (!drop.count({p.i, p.j})) kept.push_back(std::move(p));
          else result.loops.failed_candidates.emplace_back(p.i, p.j);
        }
        result.loops.pairs = std::move(kept);
      }
      // A frame moved to its place overlaps other frames there: look for them.
      added = new_pairs + verdict.rejected.size();
      more_rounds(result.rounds + options.max_rounds);
    }
  }
  result.reused = reused;
  result.seconds = SecondsSince(start);
  return result;
}

std::string LoopChunkSettingsText(const LoopStageOptions& o) {
  const WorkDir work(o.work);
  // The inputs by checksum: a chunk of other initial poses or pairs has other candidates.
  auto checksum = [](const std::string& path) {
    if (!std::filesystem::exists(path)) return std::string("none");
    const std::string bytes = ReadFileBytes(path, kMaxBinaryPayload);
    std::ostringstream s;
    s << std::hex << std::setw(16) << std::setfill('0') << Fnv1a64(bytes.data(), bytes.size());
    return s.str();
  };
  std::ostringstream t;
  t.precision(17);
  t << "# mgps loops: the settings of the first round's matches\n"
    << "min_sequence_gap " << o.candidates.min_sequence_gap << "\nmin_overlap " << o.candidates.min_overlap
    << "\nmax_per_frame " << o.candidates.max_per_frame << "\n";
  return t.str() + PairSettingsText(o.pair) + FeatureSettingsTagLine(o.work) + "sequential_pairs_fnv1a64 " +
         checksum(work.SequentialPairs()) + "\ninitial_poses_fnv1a64 " + checksum(work.InitialPoses()) + "\n";
}

namespace {

// The first round's candidates whose first frame lies in chunk `chunk` of `chunks` (position:
// CapturePositions).
std::vector<LoopCandidate> CandidatesOfChunk(const Capture& capture, const std::unordered_map<FrameId, int>& position,
                                             const std::vector<LoopCandidate>& all, int chunks, int chunk) {
  const FrameChunk frames = ChunkOfFrames(capture.frames.size(), chunks, chunk);
  std::vector<LoopCandidate> mine;
  for (const LoopCandidate& c : all)
    if (frames.Contains(static_cast<size_t>(position.at(c.i)))) mine.push_back(c);
  return mine;
}

std::string ChunkSettingsPath(const std::string& chunk_pairs) { return chunk_pairs + ".settings"; }

// The K chunk files, checked, as the matches of the first round's candidates.
CandidateMatches ReadLoopChunks(const Capture& capture, const std::vector<LoopCandidate>& all,
                                const LoopStageOptions& options) {
  const int chunks = options.frames.chunks;
  const WorkDir work(options.work);
  const std::string settings = LoopChunkSettingsText(options);
  const std::unordered_map<FrameId, int> position = CapturePositions(capture);
  CandidateMatches known;
  for (int c = 0; c < chunks; ++c) {
    const std::string path = work.LoopChunkPairs(chunks, c);
    const std::string again =
        " (run mgps loops --chunks " + std::to_string(chunks) + " --chunk " + std::to_string(c) + ")";
    if (!std::filesystem::exists(path)) throw FileError(path, "no such file" + again);
    const std::string settings_path = ChunkSettingsPath(path);
    if (!std::filesystem::exists(settings_path)) throw FileError(settings_path, "no such file" + again);
    if (ReadFileBytes(settings_path) != settings)
      throw FileError(settings_path,
                      "made with other loops settings, or from other features, sequential pairs or initial poses, "
                      "than this merge's" + again);
    PairsFile file = ReadPairs(path);
    if (file.kind != PairKind::kLoop) throw FileError(path, "not a loop pairs file");
    // Exactly the chunk's candidates, each once.
    std::set<std::pair<FrameId, FrameId>> expected;
    for (const LoopCandidate& cand : CandidatesOfChunk(capture, position, all, chunks, c))
      expected.insert({cand.i, cand.j});
    auto take = [&](const std::pair<FrameId, FrameId>& e, std::optional<FramePair> match) {
      if (!expected.erase(e))
        throw FileError(path, "pair " + std::to_string(e.first) + "-" + std::to_string(e.second) +
                                  " is not a first-round candidate of this chunk (or listed twice)" + again);
      known[e] = std::move(match);
    };
    for (FramePair& p : file.pairs) {
      const std::pair<FrameId, FrameId> e(p.i, p.j);
      take(e, std::move(p));
    }
    for (const auto& e : file.failed_candidates) take(e, std::nullopt);
    if (!expected.empty())
      throw FileError(path, "lacks candidate " + std::to_string(expected.begin()->first) + "-" +
                                std::to_string(expected.begin()->second) + " of this chunk (" +
                                std::to_string(expected.size()) + " missing)" + again);
  }
  return known;
}

}  // namespace

LoopChunkSummary MatchLoopChunk(const Capture& capture, const std::vector<FramePose>& poses,
                                const PairsFile& sequential, const LoopStageOptions& options,
                                const ProgressCallback& progress) {
  if (!options.Check()) throw UsageError("loops: invalid options (see message above)");
  if (options.frames.whole() || options.frames.chunk < 0) throw UsageError("loops: MatchLoopChunk needs a chunk");
  const auto start = std::chrono::steady_clock::now();
  const int w = capture.info.camera.width, h = capture.info.camera.height;
  const std::vector<LoopCandidate> all = FirstRoundCandidates(capture, poses, sequential, options.candidates);
  const std::unordered_map<FrameId, int> position = CapturePositions(capture);
  const std::vector<LoopCandidate> mine =
      CandidatesOfChunk(capture, position, all, options.frames.chunks, options.frames.chunk);
  std::vector<std::optional<FramePair>> found(mine.size());
  {
    const SingleThreadedOpenCv cv_threads;
    ParallelForWithProgress(mine.size(), options.threads, progress, [&](size_t k) {
      const LoopCandidate& cand = mine[k];
      found[k] = MatchFramePair(cand.i, cand.j, LoadFrameFeatures(options.work, capture.frames[position.at(cand.i)]),
                                LoadFrameFeatures(options.work, capture.frames[position.at(cand.j)]), w, h,
                                PairKind::kLoop, options.pair);
    });
  }
  LoopChunkSummary r;
  r.frames = ChunkOfFrames(capture.frames.size(), options.frames.chunks, options.frames.chunk).size();
  r.all_candidates = all.size();
  r.matches.kind = PairKind::kLoop;
  for (size_t k = 0; k < mine.size(); ++k) {
    if (found[k]) r.matches.pairs.push_back(std::move(*found[k]));
    else r.matches.failed_candidates.emplace_back(mine[k].i, mine[k].j);
  }
  r.seconds = SecondsSince(start);
  return r;
}

LoopStageSummary RunLoopStage(const LoopStageOptions& options, const StageProgress& progress,
                              LoopChunkSummary* chunk) {
  if (!options.Check()) throw UsageError("loops: invalid options (see message above)");
  const Capture capture = ReadCapture(options.capture);
  const WorkDir work(options.work);
  const PairsFile sequential = ReadPairs(work.SequentialPairs());
  const std::vector<FramePose> poses = ReadPoseTable(work.InitialPoses());
  if (!options.frames.whole() && !options.merge) {
    LoopChunkSummary c = MatchLoopChunk(capture, poses, sequential, options, progress.Loop("candidates"));
    const std::string path = work.LoopChunkPairs(options.frames.chunks, options.frames.chunk);
    // The settings last, so that they stand beside matches made with them only (the merge refuses
    // a chunk without them: an interrupted rerun with other settings).
    std::error_code ec;
    std::filesystem::remove(ChunkSettingsPath(path), ec);
    WritePairs(path, c.matches);
    WriteFileAtomic(ChunkSettingsPath(path), LoopChunkSettingsText(options));
    LoopStageSummary r;
    r.frames = c.frames;
    r.candidates = c.matches.pairs.size() + c.matches.failed_candidates.size();
    r.seconds = c.seconds;
    if (chunk) *chunk = std::move(c);
    return r;
  }
  LoopStageSummary r;
  if (options.merge) {
    const CandidateMatches known =
        ReadLoopChunks(capture, FirstRoundCandidates(capture, poses, sequential, options.candidates), options);
    r = CloseLoops(capture, poses, sequential, options, progress.Loop("candidates"), &known);
  } else {
    r = CloseLoops(capture, poses, sequential, options, progress.Loop("candidates"));
  }
  r.frames = capture.frames.size();
  WritePairs(work.LoopPairs(), r.loops);
  return r;
}

}  // namespace mgps
