#include "tools/commands.h"

#include <cstdio>
#include <string>

#include "core/error.h"
#include "core/log.h"
#include "core/options.h"
#include "core/progress.h"
#include "datasets/work_dir.h"
#include "mapping/feature_stage.h"
#include "mapping/frame_chunks.h"
#include "mapping/loop_closure.h"
#include "mapping/match_stage.h"
#include "tools/command.h"

namespace mgps {
namespace {

void AddPairFlags(ArgParser* p, FrameMatchOptions* o) {
  p->Add("ratio", &o->match.ratio, "Lowe ratio test threshold");
  p->Add("ransac-threshold", &o->ransac.threshold, "RANSAC inlier threshold, px");
  p->Add("ransac-iterations", &o->ransac.max_iterations, "RANSAC hypotheses at most");
  p->Add("seed", &o->ransac.seed, "RANSAC seed (mixed with the frame ids)");
  p->Add("min-inliers", &o->min_inliers, "inliers needed to accept a pair");
  p->Add("max-rms", &o->max_rms, "largest inlier RMS residual of an accepted pair, px");
  p->Add("min-inlier-ratio", &o->min_inlier_ratio, "inliers / ratio-test matches needed");
  p->Add("min-pair-overlap", &o->min_overlap, "footprint overlap a fitted pair must imply");
  p->Add("kdtree-min-features", &o->kdtree_min_features, "use a FLANN kd-tree from this many features (0 = never)");
  p->Add("max-features", &o->max_features, "match the strongest this many features per frame (0 = all)");
  p->Add("kdtree-trees", &o->kdtree_trees, "FLANN kd-trees");
  p->Add("kdtree-checks", &o->kdtree_checks, "FLANN leaf checks");
}

// --chunks K --chunk k: the part of the capture a task of a job array does.
void AddChunkFlags(ArgParser* p, ChunkSelection* frames, const std::string& chunk_help) {
  p->Add("chunks", &frames->chunks, "cut the capture into this many chunks of frames (0 = no chunks)");
  p->Add("chunk", &frames->chunk, chunk_help);
}

std::string FrameList(const std::vector<FrameId>& frames, size_t max_shown = 20) {
  std::string s;
  for (size_t k = 0; k < frames.size() && k < max_shown; ++k) s += (k ? " " : "") + std::to_string(frames[k]);
  if (frames.size() > max_shown) s += " ...";
  return s;
}

}  // namespace

int FeaturesCommand(int argc, const char* const* argv) {
  FeatureStageOptions o;
  ArgParser p("mgps features --capture CAPTURE_DIR --work WORK_DIR [options]",
              "Extracts SIFT features (paper settings: frame downscaled by --downscale, keypoints\n"
              "at full resolution and undistorted, unit-norm descriptors) of every frame into\n"
              "WORK_DIR/features/<frame>.feat. Frames whose .feat is up to date (newer than the\n"
              "image, whole, made with these settings) are skipped; a truncated one or one of other\n"
              "settings is made again. The run holds WORK_DIR/features locked: a second features\n"
              "run into the same work folder fails at once.\n"
              "With --chunks K --chunk k it does only chunk k of K (frames k*n/K .. (k+1)*n/K - 1, a\n"
              "task of a job array: docs/scale.md); chunks run side by side, and settings.txt is\n"
              "written by the whole-capture run after them (which finds every frame up to date).");
  AddCaptureWorkFlags(&p, &o);
  AddSiftFlags(&p, &o.sift);
  p.Add("threads", &o.threads, "threads over frames (0 = all)");
  p.Add("force", &o.force, "recompute every frame");
  AddChunkFlags(&p, &o.frames, "with --chunks: the chunk to do, 0 .. chunks - 1");
  if (!ParseStageFlags(&p, argc, argv, o, "features")) return 0;
  LogHeading("features of " + o.capture +
             (o.frames.whole() ? std::string() : " (chunk " + ChunkName(o.frames.chunks, o.frames.chunk) + ")"));
  const FeatureStageSummary s = RunFeatureStage(o, ConsoleProgress());
  LogSummary("features: " + std::to_string(s.frames) + " frames, " + std::to_string(s.extracted) + " extracted, " +
             std::to_string(s.skipped) + " up to date, " +
             (s.repaired ? std::to_string(s.repaired) + " damaged or of other settings made again, " : std::string()) +
             (s.extracted ? FormatFixed(double(s.keypoints) / s.extracted, 0) : std::string("0")) +
             " keypoints per frame, " + FormatFixed(s.extracted / std::max(s.seconds, 1e-9), 2) +
             " frames/s -> " + WorkDir(o.work).FeaturesDir());
  return 0;
}

int MatchCommand(int argc, const char* const* argv) {
  MatchStageOptions o;
  ArgParser p("mgps match --capture CAPTURE_DIR --work WORK_DIR [options]",
              "Matches every frame with its next --window frames (SIFT ratio test, 2-point rigid\n"
              "RANSAC, refit on inliers) and chains initial poses. Writes\n"
              "WORK_DIR/graph/sequential.pairs (+ .txt) and WORK_DIR/graph/initial_poses.csv.\n"
              "Frames that match nothing are reported and skipped.\n"
              "As a job array (docs/scale.md): --chunks K --chunk k matches only the frames of chunk\n"
              "k of K with their windows into WORK_DIR/graph/chunks/sequential-k-of-K.pairs; then\n"
              "--chunks K --merge combines the K chunk files (same settings) into the outputs above,\n"
              "byte for byte those of the whole run.");
  AddCaptureWorkFlags(&p, &o, "work folder (with features/)");
  p.Add("window", &o.window, "frames ahead each frame is matched with");
  p.Add("stop-after", &o.stop_after, "stop looking ahead after this many accepted pairs (0 = whole window)");
  p.Add("bridge-gaps", &o.bridge_gaps, "place components after a gap by extrapolating the motion");
  p.Add("threads", &o.threads, "threads (0 = all)");
  AddChunkFlags(&p, &o.frames, "with --chunks: match the frames of this chunk, 0 .. chunks - 1");
  p.Add("merge", &o.merge, "with --chunks: merge the chunk files into the stage's outputs");
  AddPairFlags(&p, &o.pair);
  if (!ParseStageFlags(&p, argc, argv, o, "match")) return 0;
  const bool one_chunk = !o.frames.whole() && !o.merge;
  LogHeading("match frames of " + o.capture +
             (one_chunk ? " (chunk " + ChunkName(o.frames.chunks, o.frames.chunk) + ")"
                        : o.merge ? " (merging " + std::to_string(o.frames.chunks) + " chunks)" : std::string()));
  const MatchStageSummary r = RunMatchStage(o, ConsoleProgress());
  if (one_chunk) {
    LogSummary("match: chunk " + ChunkName(o.frames.chunks, o.frames.chunk) + " (" + std::to_string(r.frames) +
               " frames): " + std::to_string(r.pairs.pairs.size()) + " of " + std::to_string(r.tried) +
               " pairs accepted, " + FormatFixed(r.frames / std::max(r.seconds, 1e-9), 1) + " frames/s -> " +
               WorkDir(o.work).SequentialChunkPairs(o.frames.chunks, o.frames.chunk));
    return 0;
  }
  if (!r.pairs.unmatched.empty())
    LogWarning("match: " + std::to_string(r.pairs.unmatched.size()) +
               " frames matched none of their neighbours and are left out: " + FrameList(r.pairs.unmatched));
  if (r.components > 1)
    LogWarning("match: the sequence falls apart into " + std::to_string(r.components) +
               " components (each becomes its own map unless loops join them)");
  LogSummary("match: " + std::to_string(r.frames) + " frames, " + std::to_string(r.pairs.pairs.size()) + " of " +
             std::to_string(r.tried) +
             " pairs accepted, " + std::to_string(r.pairs.unmatched.size()) + " unmatched frames, " +
             std::to_string(r.components) + " components, " +
             FormatFixed(r.frames / std::max(r.seconds, 1e-9), 1) + " frames/s (" +
             FormatFixed(r.tried / std::max(r.seconds, 1e-9), 1) + " pairs/s) -> " +
             WorkDir(o.work).SequentialPairs());
  return 0;
}

int LoopsCommand(int argc, const char* const* argv) {
  LoopStageOptions o;
  ArgParser p("mgps loops --capture CAPTURE_DIR --work WORK_DIR [options]",
              "Zig-zag loop closure: frames whose footprints overlap under the initial poses but\n"
              "are far apart in sequence are matched and checked against the prediction. Where the\n"
              "sequence fell apart (a gap, a smooth patch), the frames outside its largest piece are\n"
              "localized against the other pieces (by appearance) and the proposed pairs verified alike.\n"
              "Frames of weak pairs (few inliers for their overlap) are localized against all places and\n"
              "keep the place that explains their overlap best. Rounds relax the poses and repeat.\n"
              "Reads WORK_DIR/graph/{sequential.pairs,initial_poses.csv}, writes\n"
              "WORK_DIR/graph/loops.pairs (+ .txt).\n"
              "As a job array (docs/scale.md): --chunks K --chunk k matches only the first round's\n"
              "candidates whose first frame is in chunk k of K into\n"
              "WORK_DIR/graph/chunks/loops-k-of-K.pairs; then --chunks K --merge reuses the K chunk\n"
              "files' matches (same settings and inputs) and does the rest, its loops.pairs byte for\n"
              "byte the whole run's.");
  AddCaptureWorkFlags(&p, &o);
  p.Add("min-sequence-gap", &o.candidates.min_sequence_gap, "smallest sequence distance of a candidate");
  p.Add("min-overlap", &o.candidates.min_overlap, "predicted footprint overlap of a candidate");
  p.Add("max-per-frame", &o.candidates.max_per_frame, "candidates per frame at most (0 = all)");
  p.Add("max-deviation-px", &o.max_deviation_px, "verified vs predicted centre shift at most, px");
  p.Add("max-deviation-deg", &o.max_deviation_deg, "verified vs predicted turn at most, degrees");
  p.Add("appearance", &o.appearance.enabled,
        "where the sequence falls apart, localize the frames outside its largest piece against the others");
  p.Add("appearance-max-per-frame", &o.appearance.max_per_frame, "appearance: pairs proposed per localized frame");
  p.Add("appearance-min-inliers", &o.appearance.min_frame_inliers,
        "appearance: inliers in the proposed frame at least");
  p.Add("places", &o.places.enabled,
        "localize the frames of weak pairs (few inliers for their overlap) against all places and keep the place that explains them best");
  p.Add("place-weak-density", &o.places.weak_density,
        "places: a pair is weak below this fraction of the median inliers per frame of overlap");
  p.Add("place-max-per-frame", &o.places.max_per_frame, "places: pairs proposed per tested frame");
  p.Add("place-min-lead", &o.places.min_lead, "places: the best place's score over a losing one's at least");
  p.Add("relax", &o.relax,
        "between rounds, relax the chained poses over the verified pairs and check the candidates that missed their prediction again");
  p.Add("max-rounds", &o.max_rounds,
        "rounds at most; after the first, candidates come from the poses chained over what was verified");
  p.Add("threads", &o.threads, "threads (0 = all)");
  AddChunkFlags(&p, &o.frames, "with --chunks: match the first round's candidates of this chunk, 0 .. chunks - 1");
  p.Add("merge", &o.merge, "with --chunks: reuse the chunk files' matches and write loops.pairs");
  AddPairFlags(&p, &o.pair);
  if (!ParseStageFlags(&p, argc, argv, o, "loops")) return 0;
  const bool one_chunk = !o.frames.whole() && !o.merge;
  LogHeading("loops of " + o.capture +
             (one_chunk ? " (chunk " + ChunkName(o.frames.chunks, o.frames.chunk) + ")"
                        : o.merge ? " (merging " + std::to_string(o.frames.chunks) + " chunks)" : std::string()));
  LoopChunkSummary chunk;
  const LoopStageSummary r = RunLoopStage(o, ConsoleProgress(), &chunk);
  if (one_chunk) {
    LogSummary("loops: chunk " + ChunkName(o.frames.chunks, o.frames.chunk) + " (" + std::to_string(chunk.frames) +
               " frames): " + std::to_string(chunk.matches.pairs.size()) + " of " + std::to_string(r.candidates) +
               " first-round candidates matched (of " + std::to_string(chunk.all_candidates) + " in all), " +
               FormatFixed(r.candidates / std::max(r.seconds, 1e-9), 1) + " candidates/s -> " +
               WorkDir(o.work).LoopChunkPairs(o.frames.chunks, o.frames.chunk));
    return 0;
  }
  if (o.merge)
    LogSummary("loops: " + std::to_string(r.reused) + " of " + std::to_string(r.candidates) +
               " candidates' matches taken from the " + std::to_string(o.frames.chunks) + " chunk files");
  LogSummary("loops: " + std::to_string(r.frames) + " frames, " + std::to_string(r.loops.pairs.size()) + " of " +
             std::to_string(r.candidates) +
             " candidates verified in " + std::to_string(r.rounds) + " round(s), " +
             FormatFixed(r.candidates / std::max(r.seconds, 1e-9), 1) +
             " candidates/s -> " + WorkDir(o.work).LoopPairs());
  if (r.rechecked > 0)
    LogSummary("loops: " + std::to_string(r.rechecked) +
               " candidate(s) that missed the chained prediction agree with the relaxed poses of a later round");
  if (r.pieces > 1 && o.appearance.enabled)
    LogSummary("loops: the graph is " + std::to_string(r.pieces) + " pieces that hold together; by appearance " +
               std::to_string(r.appearance_localized) + " of " + std::to_string(r.appearance_queries) +
               " frames outside the largest were localized in another piece, " +
               std::to_string(r.appearance_verified) + " of " + std::to_string(r.appearance_candidates) +
               " pairs verified");
  if (r.bridges_checked > 0)
    LogSummary("loops: " + std::to_string(r.bridges_checked) + " bridge(s) of the graph checked by those pairs, " +
               std::to_string(r.overruled) + " overruled" +
               (r.overruled ? " (listed in " + WorkDir(o.work).LoopPairs() + ".txt)" : std::string()));
  if (r.place_tested > 0)
    LogSummary("loops: " + std::to_string(r.place_tested) + " frame(s) of weak pairs tested against all places, " +
               std::to_string(r.place_verified) + " of " + std::to_string(r.place_candidates) +
               " pairs by appearance verified; " + std::to_string(r.place_contested) +
               " frame(s) on more than one place, " + std::to_string(r.place_moved) + " moved, " +
               std::to_string(r.place_rejected) + " pair(s) rejected");
  return 0;
}

}  // namespace mgps
