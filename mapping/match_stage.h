// The `mgps match` stage: each frame against its next few in sequence, then the chained poses.
//
// Reads WORK/features/<frame>.feat; writes WORK/graph/sequential.pairs (+ .txt twin) and
// WORK/graph/initial_poses.csv (maximum-spanning-tree chain, one component per connected part).
// A frame that matches none of its neighbours is reported and left out; the chain continues from
// the next frame that matches (a window > 1 bridges single bad frames).
//
// Chunks (options.frames, frame_chunks.h), for a job array: a chunk run matches the frames of
// chunk k of K with their windows (the first pass) and writes only
// WORK/graph/chunks/sequential-<k>-of-<K>.pairs (+ .txt) with the settings it was made with
// and features (.settings beside it: MatchSettingsText and the tag of features/settings.txt); the
// merge run (options.merge) reads the K chunk files, checks they were made with its settings
// from the same features, and does the rest as the whole run does: the second pass across steps
// no accepted pair spans, the unmatched frames, the chain. A pair's match depends only on its
// two frames (seeded RANSAC and kd-trees), so the merged outputs are byte-identical to the whole
// run's whatever K and the thread count.
#pragma once

#include <string>
#include <vector>

#include "core/progress.h"
#include "datasets/capture.h"
#include "mapping/frame_chunks.h"
#include "mapping/frame_matcher.h"
#include "mapping/pairs.h"
#include "datasets/pose_table.h"

namespace mgps {

struct MatchStageOptions {
  // The capture folder and its work folder (features/ read, graph/ written).
  std::string capture;
  std::string work;
  // How each pair is matched and verified.
  FrameMatchOptions pair;
  // Each frame is matched with this many following frames in sequence.
  int window = 3;
  // Stop looking further ahead once this many pairs of a frame are accepted (0 = match the whole
  // window). 1 tries frame i+2 only when i+1 failed, which bridges a bad frame at a third of the
  // cost of the whole window; where no accepted pair then spans a step of the sequence, a second
  // pass tries every untried pair of the window across it (e.g. at a sweep turn).
  int stop_after = 1;
  // Place components that start after an unmatched gap by extrapolating the motion, so that
  // loop closure can join them (ChainCapture).
  bool bridge_gaps = true;
  // Threads over pairs (0 = all).
  int threads = 0;
  // The frames to match: the whole capture, or one chunk (first pass only, to a chunk file).
  ChunkSelection frames;
  // With frames.chunks = K and no chunk: combine the K chunk files into the stage's outputs.
  bool merge = false;

  bool Check() const;
};

// The options that decide which pairs are found, one `name value` line each: a chunk file is
// merged only with the same text.
std::string MatchSettingsText(const MatchStageOptions& options);

// The options of one pair's match and verification, one `name value` line each (part of
// MatchSettingsText, and of the loops stage's chunk settings).
std::string PairSettingsText(const FrameMatchOptions& pair);

// "features_settings_tag T\n": the tag of WORK/features/settings.txt (FeatureSettingsTag), or
// "none" before the whole features run has written it. Chunk files record it, so that a merge
// refuses chunks made from other features.
std::string FeatureSettingsTagLine(const std::string& work_dir);

struct MatchStageSummary {
  // Frames of this run (the capture's, or the chunk's).
  size_t frames = 0;
  PairsFile pairs;
  std::vector<FramePose> initial_poses;
  size_t tried = 0;
  int components = 0;
  double seconds = 0.0;
};

// Reads a frame's features; throws FileError naming the .feat file (missing: "run mgps features").
FeatureSet LoadFrameFeatures(const std::string& work_dir, const FrameRecord& frame);

// Matches and chains the capture (read from options.capture's folder: `capture`) without
// writing anything (whole capture; options.frames is ignored).
MatchStageSummary MatchSequence(const Capture& capture, const MatchStageOptions& options,
                                const ProgressCallback& progress = nullptr);

// The first pass over one chunk: its frames' accepted pairs (pairs.pairs; nothing unmatched,
// no poses) and the pairs tried.
MatchStageSummary MatchChunk(const Capture& capture, const MatchStageOptions& options,
                             const ProgressCallback& progress = nullptr);

// The whole run (MatchSequence, then writes the pairs file and initial poses), a chunk run
// (MatchChunk, then writes the chunk file) or the merge, as the options say (progress: loop
// "frames"). The merge throws FileError naming a chunk file that is missing ("run mgps match
// --chunks K --chunk k"), damaged, of other settings or of frames outside its chunk.
MatchStageSummary RunMatchStage(const MatchStageOptions& options, const StageProgress& progress = {});

// Components and chained poses of a set of pairs over a capture's frames.
// With bridge_gaps, a component that starts after an unmatched gap in the sequence is placed by
// constant-velocity extrapolation from the frames before the gap and shares their `component`
// (chain group), so that loop closure can look for the matches that join it; *num_components
// still counts the real connected components.
std::vector<FramePose> ChainCapture(const Capture& capture, const std::vector<const FramePair*>& pairs,
                                    int* num_components = nullptr, bool bridge_gaps = false);

}  // namespace mgps
