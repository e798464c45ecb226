// Loop-closure candidates by appearance: the localizer as a place recogniser. Where the graph
// broke (a gap, a smooth patch, a dropped frame) or hangs by a bridge, the chained poses of the
// pieces after the break may be wrong, so candidates from predicted footprint overlap
// (loop_closure.h) cannot join them. Here every frame goes into an in-memory localization
// database, each at a place of its own (images never overlap there, so a query's pose names one
// frame and its offset in it); each frame outside the largest piece is localized against the
// frames of the other pieces. A localized frame proposes a pair with the frame holding most of
// its inliers, and the pose gives the predicted transform; full matching verifies it as any
// loop candidate (CloseLoops). The cost is one localization per frame outside the largest
// piece: nothing when the graph held together, near-linear in the frames otherwise.
#pragma once

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "core/progress.h"
#include "database/localizer.h"
#include "database/map_database.h"
#include "datasets/capture.h"
#include "mapping/frame_matcher.h"
#include "mapping/pairs.h"

namespace mgps {

struct AppearanceOptions {
  // Look for candidates by appearance at all.
  bool enabled = true;
  // The database of the frames (PCA dimensions, budget per frame; its sampling seed).
  BuildDbOptions database;
  // How a frame is localized in it (the verdict of `mgps locate`).
  LocateOptions locate;
  // Pairs proposed per localized frame: the frames holding the most of its inliers, each with
  // at least `min_frame_inliers` of them.
  int max_per_frame = 2;
  int min_frame_inliers = 6;

  AppearanceOptions();
  bool Check() const;
};

struct AppearanceCandidates {
  std::vector<LoopCandidate> candidates;
  // Pieces of the frames (unmatched frames count as pieces).
  int pieces = 0;
  // Frames localized against the other pieces, and those localized.
  size_t queries = 0;
  size_t localized = 0;
};

// The localization database of a capture's frames, each at a place of its own (a grid three
// frame diagonals apart), so that a pose found in it names one frame and the offset within it.
class AppearanceIndex {
 public:
  // Builds the database from every frame of the capture (load(k) gives capture.frames[k]'s
  // features). Deterministic whatever the thread count.
  AppearanceIndex(const Capture& capture, const FeatureLoader& load, const AppearanceOptions& options,
                  int threads);
  AppearanceIndex(const AppearanceIndex&) = delete;
  AppearanceIndex& operator=(const AppearanceIndex&) = delete;

  // Localizes capture.frames[k] (features `query`) against the frames m with use(m) (positions
  // in capture.frames); each verified vote peak proposes a pair with the frame holding most of
  // its inliers (at least options.min_frame_inliers), with the localizer's pose as the
  // prediction, strongest peak first, at most max_pairs and one per frame. Thread-safe.
  std::vector<LoopCandidate> Propose(size_t k, const FeatureSet& query, const std::function<bool(size_t)>& use,
                                     int max_pairs) const;

 private:
  const Capture& capture_;
  AppearanceOptions options_;
  std::vector<Rigid2> placement_;
  MapDatabase db_;
  std::unique_ptr<Localizer> localizer_;
};

// Connected pieces of the frames under the pairs: piece id per frame of the capture (same
// order), the match graph's components first (0 = the largest), then each frame without a
// pair as a piece of its own.
std::vector<int> SequencePieces(const Capture& capture, const std::vector<FramePair>& pairs, int* count = nullptr);

// Candidates for pairs that join pieces: piece[k] is the piece of capture.frames[k] (0 = the
// largest; SequencePieces or TwoEdgeConnectedPieces), `pieces` their number. Pairs in
// `existing` are skipped. load(k) gives the features of capture.frames[k].
AppearanceCandidates FindAppearanceCandidates(const Capture& capture, const FeatureLoader& load,
                                              const std::vector<int>& piece, int pieces,
                                              const std::vector<std::pair<FrameId, FrameId>>& existing,
                                              const AppearanceOptions& options, int threads,
                                              const ProgressCallback& progress = nullptr);

}  // namespace mgps
