#include "mapping/loop_closure.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <iostream>
#include <set>

#include <opencv2/core/utility.hpp>

#include "core/error.h"
#include "core/parallel.h"
#include "mapping/match_stage.h"

namespace mgps {

bool LoopCandidateOptions::Check() const {
  if (min_sequence_gap < 1) {
    std::cerr << "loops: min-sequence-gap must be >= 1\n";
    return false;
  }
  if (!(min_overlap > 0 && min_overlap <= 1)) {
    std::cerr << "loops: min-overlap must be in (0, 1]\n";
    return false;
  }
  if (max_per_frame < 0) {
    std::cerr << "loops: max-per-frame must be >= 0\n";
    return false;
  }
  return true;
}

bool LoopStageOptions::Check() const {
  if (!(max_deviation_px > 0) || !(max_deviation_deg > 0)) {
    std::cerr << "loops: max-deviation-px and max-deviation-deg must be positive\n";
    return false;
  }
  if (threads < 0) {
    std::cerr << "loops: threads must be >= 0\n";
    return false;
  }
  if (max_rounds < 1) {
    std::cerr << "loops: max-rounds must be >= 1\n";
    return false;
  }
  return candidates.Check() && appearance.Check() && pair.Check();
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

LoopStageResult CloseLoops(const Capture& capture, const std::string& work_dir,
                           const std::vector<FramePose>& poses, const PairsFile& sequential,
                           const LoopStageOptions& options, const ProgressCallback& progress) {
  if (!options.Check()) throw UsageError("loops: invalid options (see message above)");
  const auto start = std::chrono::steady_clock::now();
  const int w = capture.info.camera.width, h = capture.info.camera.height;
  std::unordered_map<FrameId, int> position;
  for (size_t k = 0; k < capture.frames.size(); ++k) position[capture.frames[k].index] = static_cast<int>(k);
  for (const FramePose& p : poses)
    if (!position.count(p.index)) throw UsageError("loops: pose of frame " + std::to_string(p.index) + " not in the capture");
  std::vector<std::pair<FrameId, FrameId>> existing;
  for (const FramePair& p : sequential.pairs) existing.emplace_back(p.i, p.j);
  std::vector<LoopCandidate> candidates =
      FindLoopCandidates(poses, w, h, position, existing, options.candidates);
  // Where the sequence fell apart, candidates by appearance join the pieces.
  for (const LoopCandidate& c : candidates) existing.emplace_back(c.i, c.j);
  const AppearanceCandidates by_appearance = FindAppearanceCandidates(
      capture, [&](size_t k) { return LoadFrameFeatures(work_dir, capture.frames[k]); }, sequential.pairs,
      existing, options.appearance, options.threads);
  const size_t geometric = candidates.size();
  candidates.insert(candidates.end(), by_appearance.candidates.begin(), by_appearance.candidates.end());

  LoopStageResult result;
  result.loops.kind = PairKind::kLoop;
  result.appearance_candidates = by_appearance.candidates.size();
  result.pieces = by_appearance.pieces;
  result.appearance_queries = by_appearance.queries;
  result.appearance_localized = by_appearance.localized;
  const Eigen::Vector2d c((w - 1) * 0.5, (h - 1) * 0.5);
  // Matches each candidate and checks it against its prediction; adds the verified ones.
  auto verify = [&](const std::vector<LoopCandidate>& cands, size_t first_by_appearance) {
    std::vector<std::optional<FramePair>> verified(cands.size());
    std::atomic<size_t> done{0};
    const int cv_threads = cv::getNumThreads();
    cv::setNumThreads(1);
    try {
      ParallelFor(cands.size(), options.threads, [&](size_t k) {
        const LoopCandidate& cand = cands[k];
        const FeatureSet fi = LoadFrameFeatures(work_dir, capture.frames[position[cand.i]]);
        const FeatureSet fj = LoadFrameFeatures(work_dir, capture.frames[position[cand.j]]);
        auto pair = MatchFramePair(cand.i, cand.j, fi, fj, w, h, PairKind::kLoop, options.pair);
        if (pair) {
          const double dev = (pair->j_from_i * c - cand.predicted_j_from_i * c).norm();
          const double turn = AngleDistance(pair->j_from_i.theta, cand.predicted_j_from_i.theta);
          if (dev <= options.max_deviation_px && turn <= options.max_deviation_deg * M_PI / 180.0)
            verified[k] = std::move(pair);
        }
        const size_t d = ++done;
        if (progress) progress(d, cands.size());
      });
    } catch (...) {
      cv::setNumThreads(cv_threads);
      throw;
    }
    cv::setNumThreads(cv_threads);
    size_t added = 0;
    for (size_t k = 0; k < cands.size(); ++k) {
      if (verified[k]) {
        result.appearance_verified += k >= first_by_appearance;
        result.loops.pairs.push_back(std::move(*verified[k]));
        ++added;
      } else {
        result.loops.failed_candidates.emplace_back(cands[k].i, cands[k].j);
      }
    }
    result.candidates += cands.size();
    return added;
  };
  size_t added = verify(candidates, geometric);
  result.rounds = 1;
  // Further rounds: candidates from the poses chained over everything verified so far (pieces
  // joined by appearance now lie where they belong), until a round verifies nothing new.
  while (added > 0 && result.rounds < options.max_rounds) {
    for (const LoopCandidate& cand : candidates) existing.emplace_back(cand.i, cand.j);
    std::vector<const FramePair*> all;
    for (const FramePair& p : sequential.pairs) all.push_back(&p);
    for (const FramePair& p : result.loops.pairs) all.push_back(&p);
    const std::vector<FramePose> chained = ChainCapture(capture, all, nullptr, /*bridge_gaps=*/true);
    candidates = FindLoopCandidates(chained, w, h, position, existing, options.candidates);
    if (candidates.empty()) break;
    added = verify(candidates, candidates.size());
    ++result.rounds;
  }
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return result;
}

LoopStageResult RunLoopStage(const Capture& capture, const std::string& work_dir,
                             const LoopStageOptions& options, const ProgressCallback& progress) {
  const PairsFile sequential = ReadPairs(SequentialPairsPath(work_dir));
  const std::vector<FramePose> poses = ReadPoseTable(InitialPosesPath(work_dir));
  LoopStageResult r = CloseLoops(capture, work_dir, poses, sequential, options, progress);
  WritePairs(LoopPairsPath(work_dir), r.loops);
  return r;
}

}  // namespace mgps
