#include "mapping/appearance.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <iostream>
#include <set>
#include <unordered_map>

#include "core/options.h"
#include "core/parallel.h"
#include "database/pca.h"
#include "mapping/match_graph.h"

namespace mgps {
AppearanceOptions::AppearanceOptions() {
  // Frames of one capture share the camera height; 16 dimensions tell frames apart better
  // than 8 at the same budget.
  database.dims = 16;
}

bool AppearanceOptions::Check() const {
  if (max_per_frame < 1) return OptionError("loops: appearance max-per-frame must be >= 1");
  if (min_frame_inliers < 3) return OptionError("loops: appearance min-frame-inliers must be >= 3");
  return database.Check() && locate.Check();
}

std::vector<int> SequencePieces(const Capture& capture, const std::vector<FramePair>& pairs, int* count) {
  std::vector<FrameId> frames;
  for (const FrameRecord& f : capture.frames) frames.push_back(f.index);
  std::vector<const FramePair*> edges;
  for (const FramePair& p : pairs) edges.push_back(&p);
  return TwoEdgeConnectedPieces(MatchGraph::Build(frames, edges), /*bridges=*/{}, count);
}

AppearanceIndex::AppearanceIndex(const Capture& capture, const FeatureLoader& load,
                                 const AppearanceOptions& options, int threads)
    : capture_(capture), options_(options) {
  const int w = capture.info.camera.width, h = capture.info.camera.height;
  const size_t n = capture.frames.size();
  // Every frame at a place of its own: a grid with three frame diagonals between places, so
  // that no vote for one frame's centre falls near another's.
  const double spacing = 3.0 * std::hypot(w, h);
  const int columns = std::max(1, static_cast<int>(std::ceil(std::sqrt(static_cast<double>(n)))));
  std::vector<DatabaseSource> sources(n);
  placement_.resize(n);
  for (size_t k = 0; k < n; ++k) {
    placement_[k] = Rigid2(0.0, spacing * static_cast<double>(k % columns), spacing * static_cast<double>(k / columns));
    sources[k] = {capture.frames[k].file, Sim2(placement_[k])};
  }
  BuildDbOptions db_options = options.database;
  db_options.threads = threads;
  db_ = BuildMapDatabase(sources, load, ReadPcaBasis(UniversalBasisPath()), db_options);
  db_.frame_width = w;
  db_.frame_height = h;
  localizer_ = std::make_unique<Localizer>(db_, options.locate);
}

std::vector<LoopCandidate> AppearanceIndex::Propose(size_t k, const FeatureSet& query,
                                                    const std::function<bool(size_t)>& use,
                                                    int max_pairs) const {
  std::vector<LoopCandidate> out;
  if (query.size() < 2) return out;
  const int w = capture_.info.camera.width, h = capture_.info.camera.height;
  const Localizer& localizer = *localizer_;
  const Eigen::Vector2d centre = localizer.FrameCentre(query, cv::Size(w, h));
  std::vector<MapMatch> matches;
  for (const MapMatch& m : localizer.Search(query, localizer.Project(query)))
    if (use(db_.features[m.db].image)) matches.push_back(m);
  const VoteResult vote = localizer.Vote(query, matches, centre);
  std::vector<PoseHypothesis> hyps = localizer.VerifyPeaks(query, matches, vote, centre);
  // A frame may overlap several frames, each at a place of its own, so the verdict's
  // distinctness test does not apply; full matching verifies each pair.
  std::stable_sort(hyps.begin(), hyps.end(), [](const PoseHypothesis& a, const PoseHypothesis& b) {
    return a.inliers.size() > b.inliers.size();
  });
  std::set<size_t> taken;
  for (const PoseHypothesis& hyp : hyps) {
    if (static_cast<int>(out.size()) >= max_pairs) break;
    if (!hyp.ok || static_cast<int>(hyp.inliers.size()) < options_.min_frame_inliers) continue;
    if (hyp.rms_px > options_.locate.verdict.max_rms_px) continue;
    std::unordered_map<uint32_t, int> per_image;
    for (int m : hyp.inliers) ++per_image[db_.features[matches[m].db].image];
    uint32_t image = 0;
    int most = 0;
    for (const auto& e : per_image)
      if (e.second > most || (e.second == most && e.first < image)) image = e.first, most = e.second;
    if (most < options_.min_frame_inliers || taken.count(image)) continue;
    taken.insert(image);
    const Rigid2 image_from_query = placement_[image].Inverse() * hyp.RigidAt(centre);
    LoopCandidate cand;
    const FrameId a = capture_.frames[k].index, b = capture_.frames[image].index;
    cand.i = std::min(a, b);
    cand.j = std::max(a, b);
    cand.predicted_j_from_i = a < b ? image_from_query : image_from_query.Inverse();
    cand.overlap = FootprintOverlap(cand.predicted_j_from_i, w, h);
    out.push_back(cand);
  }
  return out;
}

AppearanceCandidates FindAppearanceCandidates(const Capture& capture, const FeatureLoader& load,
                                              const std::vector<int>& piece, int pieces,
                                              const std::vector<std::pair<FrameId, FrameId>>& existing,
                                              const AppearanceOptions& options, int threads,
                                              const ProgressCallback& progress) {
  AppearanceCandidates out;
  out.pieces = pieces;
  if (!options.enabled || out.pieces < 2) return out;
  const AppearanceIndex index(capture, load, options, threads);
  const size_t n = capture.frames.size();
  std::vector<size_t> queries;
  for (size_t k = 0; k < n; ++k)
    if (piece[k] != 0) queries.push_back(k);
  out.queries = queries.size();
  std::vector<std::vector<LoopCandidate>> found(queries.size());
  std::atomic<size_t> done{0};
  ParallelFor(queries.size(), threads, [&](size_t q) {
    const size_t k = queries[q];
    // Only the other pieces: a frame's own piece would find its neighbours again.
    found[q] = index.Propose(k, load(k), [&](size_t m) { return piece[m] != piece[k]; }, options.max_per_frame);
    const size_t d = ++done;
    if (progress) progress(d, queries.size());
  });
  std::set<std::pair<FrameId, FrameId>> known;
  for (const auto& e : existing) known.insert({std::min(e.first, e.second), std::max(e.first, e.second)});
  for (size_t q = 0; q < queries.size(); ++q) {
    out.localized += !found[q].empty();
    for (const LoopCandidate& c : found[q])
      if (known.insert({c.i, c.j}).second) out.candidates.push_back(c);
  }
  return out;
}

}  // namespace mgps
