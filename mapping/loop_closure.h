// Zig-zag loop closure (paper section "Image Stitching"): frames whose footprints overlap under
// the current pose estimate but are far apart in sequence (the neighbouring sweeps) are
// candidates; each is verified by matching and by agreeing with the estimate.
//
// Candidates come from a uniform grid over footprint centres (cell = frame diagonal), so their
// generation costs O(frames * frames per neighbourhood), near-linear in the capture size.
//
// Chunks (options.frames, frame_chunks.h), for a job array: matching the candidates is the
// stage's cost, and the first round's candidates follow from its inputs alone (initial_poses.csv
// and sequential.pairs). A chunk run matches the first round's candidates whose first frame lies
// in chunk k of K and writes WORK/graph/chunks/loops-<k>-of-<K>.pairs (+ .txt): each candidate's
// match as MatchFramePair returns it (pairs), or none (failed_candidates), before the check
// against the prediction, with its settings beside it (.settings: LoopChunkSettingsText). The
// merge (options.merge) reads the K files, checks them (settings, and that each holds exactly
// its chunk's candidates) and runs the whole stage with their matches as CandidateMatches, so
// it matches only what later rounds, appearance and the place test propose. A pair's match
// depends only on its two frames and the settings (seeded RANSAC and kd-trees), so the merged
// loops.pairs is byte for byte the whole run's whatever K and the thread count.
#pragma once

#include <map>
#include <optional>
#include <string>
#include <unordered_map>
#include <utility>
#include <vector>

#include "core/progress.h"
#include "datasets/capture.h"
#include "mapping/appearance.h"
#include "mapping/frame_chunks.h"
#include "mapping/frame_matcher.h"
#include "mapping/pairs.h"
#include "datasets/pose_table.h"

namespace mgps {

struct LoopCandidateOptions {
  // Frames closer than this in sequence are never candidates (the sequential window covers them).
  int min_sequence_gap = 4;
  // Predicted footprint overlap needed, fraction of a frame.
  double min_overlap = 0.15;
  // Keep at most this many candidates per frame (largest overlap first; 0 = all).
  int max_per_frame = 4;

  bool Check() const;
};

// Spatial hash of frame footprint centres (map pixels).
class FootprintIndex {
 public:
  // cell: grid cell size in map pixels.
  explicit FootprintIndex(double cell);
  void Insert(int item, const Eigen::Vector2d& centre);
  // Items whose centre lies within `radius` of `centre` (radius <= cell searches 3x3 cells).
  std::vector<int> Near(const Eigen::Vector2d& centre, double radius) const;

 private:
  static int64_t Key(int64_t gx, int64_t gy) { return (gx << 32) ^ (gy & 0xffffffff); }
  double cell_;
  std::unordered_map<int64_t, std::vector<std::pair<int, Eigen::Vector2d>>> cells_;
};

// Candidates among posed frames of the same component; pairs in `existing` are skipped.
// sequence_position maps a frame id to its position in the capture.
std::vector<LoopCandidate> FindLoopCandidates(const std::vector<FramePose>& poses, int width,
                                              int height,
                                              const std::unordered_map<FrameId, int>& sequence_position,
                                              const std::vector<std::pair<FrameId, FrameId>>& existing,
                                              const LoopCandidateOptions& options);

// The test of frames against all places (CloseLoops): a ground that holds a copy of a frame's
// content elsewhere (a photo made tileable by cloning, a repeated layout) can give a frame
// several pairs that agree with each other on the wrong place, and none that contradicts them.
// Such pairs see only the copied part of the overlap they claim, so their inliers per unit of
// footprint overlap are low: the frames of weak pairs are localized by appearance against every
// frame they have no pair with, the new pairs verified, and JudgePlaces keeps the place that
// explains the frame's overlap with the map best.
struct PlaceTestOptions {
  // Run the test at all.
  bool enabled = true;
  // A pair is weak when its inliers per frame of footprint overlap (FootprintOverlap under its
  // own transform) are below this fraction of the median over all pairs.
  double weak_density = 0.5;
  // Pairs proposed by appearance per tested frame, with frames it has no pair with yet.
  int max_per_frame = 4;
  // A place loses when the best place's score is at least this many times its own
  // (JudgePlaces); closer calls keep every pair (the bundle's rejection judges them).
  double min_lead = 1.5;

  bool Check() const;
};

// Where the pairs of one frame put it: pairs that agree (within max_deviation_px at the frame
// centre and max_deviation_rad) under the poses chained over the other pairs, relaxed over those
// that touch none of the judged frames (RelaxPoses; the other judged frames then placed from
// their strongest pair with a frame those hold), form a place;
// places are compared within one connected part of the graph without the frame.
struct PlaceVerdict {
  // Frames judged whose pairs supported more than one place, and of those the frames whose
  // place before the test (that of its strongest pair, sequential first) lost.
  std::vector<FrameId> contested;
  std::vector<FrameId> moved;
  // Positions in `pairs` of the pairs rejected: they put their frame at a losing place.
  std::vector<size_t> rejected;
};

// For each frame of `frames` (in that order, each seeing the rejections before it): its places
// from `pairs`, each scored by its pairs' inliers over the footprint overlap, at that place, of
// the frame with every frame posed in that part (sum of FootprintOverlap). A place on a copy of
// the frame's content overlaps frames it does not match (or matches only on the copied part),
// the true place is explained by the pairs there. The best place wins when its score is at
// least min_lead times another's; the pairs of the places it beats are rejected.
PlaceVerdict JudgePlaces(const Capture& capture, const std::vector<const FramePair*>& pairs,
                         const std::vector<FrameId>& frames, int width, int height, double max_deviation_px,
                         double max_deviation_rad, double min_lead);

struct LoopStageOptions {
  // The capture folder and its work folder (features/ and graph/ read, graph/loops.pairs written).
  std::string capture;
  std::string work;
  LoopCandidateOptions candidates;
  // Candidates by appearance where the sequence fell apart (appearance.h).
  AppearanceOptions appearance;
  // The frames of weak pairs against all places.
  PlaceTestOptions places;
  // Matching and verification of a candidate (same checks as sequential pairs).
  FrameMatchOptions pair;
  // A verified transform must move the frame centre within this many px of the prediction.
  double max_deviation_px = 60.0;
  // ... and turn it within this many degrees of the prediction.
  double max_deviation_deg = 5.0;
  // Rounds at most: after the first, candidates come from the poses chained over the pairs
  // verified so far, until a round verifies nothing new.
  int max_rounds = 4;
  // Between rounds, relax the chained poses by least squares over the verified pairs
  // (RelaxPoses in match_graph.h) and check the candidates that matched but missed their
  // prediction again against them (chained poses drift along long sweeps).
  bool relax = true;
  // Threads over candidates (0 = all).
  int threads = 0;
  // The candidates to match: the whole stage, or the first round's candidates of one chunk
  // (those whose first frame lies in it), to a chunk file.
  ChunkSelection frames;
  // With frames.chunks = K and no chunk: the whole stage, reusing the K chunk files' matches.
  bool merge = false;

  bool Check() const;
};

// Matches of candidates made before (the chunk files), keyed by (i, j): what MatchFramePair
// returned for the pair (nullopt: no match), before the check against the prediction.
using CandidateMatches = std::map<std::pair<FrameId, FrameId>, std::optional<FramePair>>;

// The candidates of the first round: from `poses` (initial_poses.csv), skipping the pairs of
// `sequential` (as CloseLoops finds them).
std::vector<LoopCandidate> FirstRoundCandidates(const Capture& capture, const std::vector<FramePose>& poses,
                                                const PairsFile& sequential, const LoopCandidateOptions& options);

// What a loops chunk file is made from, one `name value` line each: the candidate and pair
// settings, the features' tag and the checksums of the two inputs. The merge reuses a chunk file
// only with the same text.
std::string LoopChunkSettingsText(const LoopStageOptions& options);

// The verdict on the bridges of a match graph (FindBridges) from pairs verified later.
struct BridgeCheck {
  // Bridges checked (those that a later pair joins across) and the pairs overruled, (i, j).
  size_t checked = 0;
  std::vector<std::pair<FrameId, FrameId>> overruled;
  // Positions in `joining` of the later pairs rejected (they disagree with the side that won).
  std::vector<size_t> rejected;
};

// A bridge of the match graph is a pair that no cycle checks: on self-similar ground (pavers, a
// repeated layout) or across a gap, one wrong sequential pair bends everything after it. The
// pairs of `joining` (verified later, e.g. by appearance) that link frames of one component of
// the graph over `base` but of different pieces (TwoEdgeConnectedPieces) are the evidence: each
// crosses the bridges on its path between the pieces, and agrees with the poses chained over
// `base` (within max_deviation_px at the frame centre and max_deviation_rad) or not. For a
// bridge, the pairs that cross it and agree count as votes for it, with the bridge itself; the
// largest group of crossing pairs that disagree and agree among themselves on where its side j
// lies is its rival. The bridge with the largest lead of rival over support is overruled, its
// side j moved where the rival puts it, and the rest judged again, until no rival leads. Bridges
// in a chain share their crossing pairs; of those with the same lead the weakest (fewest
// inliers) goes. A tie keeps the bridge: a pair found by searching the whole capture had more
// chances to match by accident than one the sequence proposed. The joining pairs that still
// disagree are rejected. Pairs between different components of `base` are not judged here.
BridgeCheck CheckBridges(const Capture& capture, const std::vector<const FramePair*>& base,
                         const std::vector<const FramePair*>& joining, int width, int height,
                         double max_deviation_px, double max_deviation_rad);

struct LoopStageSummary {
  // Frames of the capture.
  size_t frames = 0;
  PairsFile loops;
  size_t candidates = 0;
  // Of those, proposed by appearance; the pieces of the sequential graph; the frames outside
  // its largest piece that were localized against the others (of those tried).
  size_t appearance_candidates = 0;
  size_t appearance_verified = 0;
  int pieces = 0;
  size_t appearance_queries = 0;
  size_t appearance_localized = 0;
  // Bridges of the graph after the first round that pairs by appearance joined across, and the
  // pairs overruled (also in loops.overruled).
  size_t bridges_checked = 0;
  size_t overruled = 0;
  // The place test: frames tested, pairs it proposed and verified, frames whose pairs supported
  // more than one place, frames moved off their place and the pairs rejected (sequential
  // ones also in loops.overruled).
  size_t place_tested = 0;
  size_t place_candidates = 0;
  size_t place_verified = 0;
  size_t place_contested = 0;
  size_t place_moved = 0;
  size_t place_rejected = 0;
  // Candidates that matched but missed the chained prediction and agreed with the relaxed
  // poses of a later round.
  size_t rechecked = 0;
  // Rounds run.
  int rounds = 0;
  // Candidates whose match came from CandidateMatches (the chunk files) rather than matching.
  size_t reused = 0;
  double seconds = 0.0;
};

// Finds and verifies candidates from the given poses of the capture (read from
// options.capture's folder; features from options.work), writing no files (whole stage;
// options.frames is ignored). A candidate in `known` takes its match from there.
LoopStageSummary CloseLoops(const Capture& capture, const std::vector<FramePose>& poses,
                            const PairsFile& sequential, const LoopStageOptions& options,
                            const ProgressCallback& progress = nullptr, const CandidateMatches* known = nullptr);

struct LoopChunkSummary {
  // Frames of the chunk, and the first round's candidates of the whole capture.
  size_t frames = 0;
  size_t all_candidates = 0;
  // The chunk's candidates: matched (pairs) or not (failed_candidates).
  PairsFile matches;
  double seconds = 0.0;
};

// The first round's candidates whose first frame lies in chunk options.frames, matched.
LoopChunkSummary MatchLoopChunk(const Capture& capture, const std::vector<FramePose>& poses,
                                const PairsFile& sequential, const LoopStageOptions& options,
                                const ProgressCallback& progress = nullptr);

// Reads WORK/graph/sequential.pairs and initial_poses.csv; the whole run and the merge write
// WORK/graph/loops.pairs, a chunk run its chunk file (then `chunk`, if given, gets its summary).
// The merge throws FileError naming a chunk file that is missing ("run mgps loops --chunks K
// --chunk k"), damaged, of other settings or inputs, or not holding exactly its chunk's
// candidates. (progress: loop "candidates").
LoopStageSummary RunLoopStage(const LoopStageOptions& options, const StageProgress& progress = {},
                              LoopChunkSummary* chunk = nullptr);

}  // namespace mgps
