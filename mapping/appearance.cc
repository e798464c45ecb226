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

AppearanceCandidates FindAppearanceCandidates(const Capture& capture, const FeatureLoader& load,
                                              const std::vector<int>& piece, int pieces,
                                              const std::vector<std::pair<FrameId, FrameId>>& existing,
                                              const AppearanceOptions& options, int threads,
                                              const ProgressCallback& progress) {
  AppearanceCandidates out;
  out.pieces = pieces;
  if (!options.enabled || out.pieces < 2) return out;
  const int w = capture.info.camera.width, h = capture.info.camera.height;
  const size_t n = capture.frames.size();

  // Every frame at a place of its own: a grid with three frame diagonals between places, so
  // that no vote for one frame's centre falls near another's.
  const double spacing = 3.0 * std::hypot(w, h);
  const int columns = std::max(1, static_cast<int>(std::ceil(std::sqrt(static_cast<double>(n)))));
  std::vector<DatabaseSource> sources(n);
  std::vector<Rigid2> placement(n);
  for (size_t k = 0; k < n; ++k) {
    placement[k] = Rigid2(0.0, spacing * static_cast<double>(k % columns), spacing * static_cast<double>(k / columns));
    sources[k] = {capture.frames[k].file, Sim2(placement[k])};
  }
  BuildDbOptions db_options = options.database;
  db_options.threads = threads;
  MapDatabase db = BuildMapDatabase(sources, load, ReadPcaBasis(UniversalBasisPath()), db_options);
  db.frame_width = w;
  db.frame_height = h;
  const Localizer localizer(db, options.locate);

  std::vector<size_t> queries;
  for (size_t k = 0; k < n; ++k)
    if (piece[k] != 0) queries.push_back(k);
  out.queries = queries.size();
  std::vector<std::vector<LoopCandidate>> found(queries.size());
  std::vector<char> localized(queries.size(), 0);
  std::atomic<size_t> done{0};
  ParallelFor(queries.size(), threads, [&](size_t q) {
    const size_t k = queries[q];
    const FeatureSet query = load(k);
    if (query.size() >= 2) {
      const Eigen::Vector2d centre = localizer.FrameCentre(query, cv::Size(w, h));
      // Only the other pieces: a frame's own piece would find its neighbours again.
      std::vector<MapMatch> matches;
      for (const MapMatch& m : localizer.Search(query, localizer.Project(query)))
        if (piece[db.features[m.db].image] != piece[k]) matches.push_back(m);
      const VoteResult vote = localizer.Vote(query, matches, centre);
      std::vector<PoseHypothesis> hyps = localizer.VerifyPeaks(query, matches, vote, centre);
      // A frame may overlap several frames of another piece, each at a place of its own, so
      // the verdict's distinctness test does not apply; full matching verifies each pair.
      std::stable_sort(hyps.begin(), hyps.end(), [](const PoseHypothesis& a, const PoseHypothesis& b) {
        return a.inliers.size() > b.inliers.size();
      });
      std::set<size_t> taken;
      for (const PoseHypothesis& hyp : hyps) {
        if (!hyp.ok || static_cast<int>(hyp.inliers.size()) < options.min_frame_inliers) continue;
        if (hyp.rms_px > options.locate.max_rms_px) continue;
        std::unordered_map<uint32_t, int> per_image;
        for (int m : hyp.inliers) ++per_image[db.features[matches[m].db].image];
        uint32_t image = 0;
        int most = 0;
        for (const auto& e : per_image)
          if (e.second > most || (e.second == most && e.first < image)) image = e.first, most = e.second;
        if (most < options.min_frame_inliers || taken.count(image)) continue;
        taken.insert(image);
        localized[q] = 1;
        const Rigid2 image_from_query = placement[image].Inverse() * hyp.RigidAt(centre);
        LoopCandidate cand;
        const FrameId a = capture.frames[k].index, b = capture.frames[image].index;
        cand.i = std::min(a, b);
        cand.j = std::max(a, b);
        cand.predicted_j_from_i = a < b ? image_from_query : image_from_query.Inverse();
        cand.overlap = FootprintOverlap(cand.predicted_j_from_i, w, h);
        found[q].push_back(cand);
        if (static_cast<int>(taken.size()) >= options.max_per_frame) break;
      }
    }
    const size_t d = ++done;
    if (progress) progress(d, queries.size());
  });
  std::set<std::pair<FrameId, FrameId>> known;
  for (const auto& e : existing) known.insert({std::min(e.first, e.second), std::max(e.first, e.second)});
  for (size_t q = 0; q < queries.size(); ++q) {
    out.localized += localized[q];
    for (const LoopCandidate& c : found[q])
      if (known.insert({c.i, c.j}).second) out.candidates.push_back(c);
  }
  return out;
}

}  // namespace mgps
