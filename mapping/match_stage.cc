#include "mapping/match_stage.h"

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <iostream>
#include <mutex>
#include <optional>
#include <set>
#include <sstream>

#include <opencv2/core/utility.hpp>

#include "core/binary_io.h"
#include "core/error.h"
#include "core/features.h"
#include "core/options.h"
#include "core/parallel.h"
#include "datasets/work_dir.h"
#include "mapping/match_graph.h"

namespace mgps {
namespace fs = std::filesystem;

bool MatchStageOptions::Check() const {
  if (capture.empty() || work.empty()) return OptionError("match: the capture and work folders are required");
  if (window < 1) return OptionError("match: window must be >= 1");
  if (stop_after < 0) return OptionError("match: stop-after must be >= 0");
  if (threads < 0) return OptionError("match: threads must be >= 0");
  if (!frames.CheckWithMerge("match", merge, "match one chunk")) return false;
  return pair.Check();
}

FeatureSet LoadFrameFeatures(const std::string& work_dir, const FrameRecord& frame) {
  const std::string path = WorkDir(work_dir).Features(frame);
  if (!fs::exists(path)) throw FileError(path, "no such file (run mgps features first)");
  return ReadFeatures(path);
}

std::vector<FramePose> ChainCapture(const Capture& capture, const std::vector<const FramePair*>& pairs,
                                    int* num_components, bool bridge_gaps) {
  std::vector<FrameId> ids;
  for (const FrameRecord& f : capture.frames) ids.push_back(f.index);
  const MatchGraph graph = MatchGraph::Build(ids, pairs);
  if (num_components) *num_components = graph.num_components;
  std::vector<FramePose> poses = ChainPoses(graph);
  if (!bridge_gaps || graph.num_components < 2) return poses;
  // Walk the sequence; when a component not yet placed begins, move it so that its first frame
  // continues the motion of the last two frames before it.
  std::unordered_map<FrameId, size_t> at;
  for (size_t k = 0; k < poses.size(); ++k) at[poses[k].index] = k;
  std::unordered_map<int, int> group;  // component -> group
  int last = -1, prev = -1;            // positions in `poses` of the last two placed frames
  int last_seq = -1;
  for (size_t s = 0; s < capture.frames.size(); ++s) {
    auto it = at.find(capture.frames[s].index);
    if (it == at.end()) continue;
    const int k = static_cast<int>(it->second);
    const int c = poses[k].component;
    if (!group.count(c)) {
      if (last >= 0 && prev >= 0) {
        const Rigid2 step = poses[prev].map_from_frame.Inverse() * poses[last].map_from_frame;
        Rigid2 predicted = poses[last].map_from_frame;
        for (int g = 0; g < static_cast<int>(s) - last_seq; ++g) predicted = predicted * step;
        const Rigid2 move = predicted * poses[k].map_from_frame.Inverse();
        for (FramePose& p : poses)
          if (p.component == c) p.map_from_frame = move * p.map_from_frame;
        group[c] = group[poses[last].component];
      } else {
        group[c] = c;
      }
    }
    prev = last;
    last = k;
    last_seq = static_cast<int>(s);
  }
  for (FramePose& p : poses) p.component = group[p.component];
  return poses;
}

namespace {

// The first pass over frames [chunk.begin, chunk.end): each against its window, stopping after
// stop_after accepted pairs; found[a - chunk.begin] holds frame a's pairs in window order.
std::vector<std::vector<FramePair>> FirstPass(const Capture& capture, const std::string& work_dir,
                                              const MatchStageOptions& options, const FrameChunk& chunk,
                                              const ProgressCallback& progress) {
  const int n = static_cast<int>(capture.frames.size());
  const int w = capture.info.camera.width, h = capture.info.camera.height;
  std::vector<std::vector<FramePair>> found(chunk.size());
  ParallelForWithProgress(chunk.size(), options.threads, progress, [&](size_t k) {
    const int a = static_cast<int>(chunk.begin + k);
    const FrameRecord& fi = capture.frames[a];
    const FeatureSet features_i = LoadFrameFeatures(work_dir, fi);
    for (int b = a + 1; b < std::min(n, a + 1 + options.window); ++b) {
      const FrameRecord& fj = capture.frames[b];
      const FeatureSet features_j = LoadFrameFeatures(work_dir, fj);
      auto pair = MatchFramePair(fi.index, fj.index, features_i, features_j, w, h, PairKind::kSequential,
                                 options.pair);
      if (pair) found[k].push_back(std::move(*pair));
      if (options.stop_after > 0 && static_cast<int>(found[k].size()) >= options.stop_after) break;
    }
  });
  return found;
}

// The rest of the stage over the first pass's pairs of every frame (found[a], capture order):
// the second pass, the unmatched frames and the chain.
MatchStageSummary FinishSequence(const Capture& capture, const std::string& work_dir,
                                const MatchStageOptions& options, std::vector<std::vector<FramePair>> found) {
  const int n = static_cast<int>(capture.frames.size());
  const int w = capture.info.camera.width, h = capture.info.camera.height;
  MatchStageSummary result;
  result.pairs.kind = PairKind::kSequential;
  // Second pass: where no accepted pair spans the step between frames k and k+1 (stop_after
  // skipped pairs that would have), try every untried pair of the window across that step.
  {
    std::vector<bool> covered(n, false);
    std::set<std::pair<int, int>> tried_pairs;
    for (int a = 0; a < n; ++a) {
      const int end = std::min(n, a + 1 + options.window);
      for (int b = a + 1; b < end; ++b) {
        bool accepted = false;
        for (const FramePair& p : found[a]) accepted |= p.j == capture.frames[b].index;
        if (accepted)
          for (int k = a; k < b; ++k) covered[k] = true;
      }
    }
    // Pairs tried in pass 1: a's window up to its first accepted pairs (stop_after).
    for (int a = 0; a < n; ++a) {
      int accepted = 0;
      for (int b = a + 1; b < std::min(n, a + 1 + options.window); ++b) {
        tried_pairs.insert({a, b});
        for (const FramePair& p : found[a]) accepted += p.j == capture.frames[b].index;
        if (options.stop_after > 0 && accepted >= options.stop_after) break;
      }
    }
    result.tried = tried_pairs.size();
    std::vector<std::pair<int, int>> extra;
    for (int k = 0; k + 1 < n; ++k) {
      if (covered[k]) continue;
      for (int a = std::max(0, k - options.window + 1); a <= k; ++a)
        for (int b = k + 1; b < std::min(n, a + 1 + options.window); ++b)
          if (!tried_pairs.count({a, b})) {
            tried_pairs.insert({a, b});
            extra.emplace_back(a, b);
          }
    }
    result.tried += extra.size();
    std::vector<std::optional<FramePair>> extra_found(extra.size());
    {
      ParallelFor(extra.size(), options.threads, [&](size_t e) {
        const FrameRecord& fi = capture.frames[extra[e].first];
        const FrameRecord& fj = capture.frames[extra[e].second];
        extra_found[e] = MatchFramePair(fi.index, fj.index, LoadFrameFeatures(work_dir, fi),
                                        LoadFrameFeatures(work_dir, fj), w, h, PairKind::kSequential,
                                        options.pair);
      });
    }
    for (size_t e = 0; e < extra.size(); ++e)
      if (extra_found[e]) found[extra[e].first].push_back(std::move(*extra_found[e]));
    for (auto& list : found)
      std::sort(list.begin(), list.end(), [](const FramePair& x, const FramePair& y) { return x.j < y.j; });
  }
  std::vector<bool> matched(n, false);
  std::unordered_map<FrameId, int> pos;
  for (int k = 0; k < n; ++k) pos[capture.frames[k].index] = k;
  for (int k = 0; k < n; ++k) {
    for (FramePair& p : found[k]) {
      matched[pos[p.i]] = matched[pos[p.j]] = true;
      result.pairs.pairs.push_back(std::move(p));
    }
  }
  for (int k = 0; k < n; ++k)
    if (!matched[k]) result.pairs.unmatched.push_back(capture.frames[k].index);
  std::vector<const FramePair*> ptrs;
  for (const FramePair& p : result.pairs.pairs) ptrs.push_back(&p);
  result.initial_poses = ChainCapture(capture, ptrs, &result.components, options.bridge_gaps);
  return result;
}

double SecondsSince(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

std::string SettingsPath(const std::string& chunk_pairs) { return chunk_pairs + ".settings"; }

// What a chunk file was made from: the match settings and the features' (the tag of
// WORK/features/settings.txt, "none" before the whole features run has written it).
std::string ChunkSettingsText(const MatchStageOptions& options, const std::string& work_dir) {
  return MatchSettingsText(options) + FeatureSettingsTagLine(work_dir);
}

// The K chunk files, checked, as the first pass's pairs of every frame (capture order).
std::vector<std::vector<FramePair>> ReadChunks(const Capture& capture, const std::string& work_dir,
                                               const MatchStageOptions& options) {
  const size_t n = capture.frames.size();
  const int chunks = options.frames.chunks;
  const std::string settings = ChunkSettingsText(options, work_dir);
  std::unordered_map<FrameId, size_t> pos;
  for (size_t k = 0; k < n; ++k) pos[capture.frames[k].index] = k;
  std::vector<std::vector<FramePair>> found(n);
  for (int c = 0; c < chunks; ++c) {
    const std::string path = WorkDir(work_dir).SequentialChunkPairs(chunks, c);
    const std::string again =
        " (run mgps match --chunks " + std::to_string(chunks) + " --chunk " + std::to_string(c) + ")";
    if (!fs::exists(path)) throw FileError(path, "no such file" + again);
    const std::string settings_path = SettingsPath(path);
    if (!fs::exists(settings_path)) throw FileError(settings_path, "no such file" + again);
    if (ReadFileBytes(settings_path) != settings)
      throw FileError(settings_path,
                      "made with other match settings, or from other features, than this merge's" + again);
    const FrameChunk chunk = ChunkOfFrames(n, chunks, c);
    PairsFile file = ReadPairs(path);
    if (file.kind != PairKind::kSequential) throw FileError(path, "not a sequential pairs file");
    for (FramePair& p : file.pairs) {
      auto i = pos.find(p.i), j = pos.find(p.j);
      if (i == pos.end() || j == pos.end())
        throw FileError(path, "pair " + std::to_string(p.i) + "-" + std::to_string(p.j) +
                                  " names a frame the capture does not have (a chunk of another capture?)");
      if (!chunk.Contains(i->second) || j->second <= i->second ||
          j->second - i->second > static_cast<size_t>(options.window))
        throw FileError(path, "pair " + std::to_string(p.i) + "-" + std::to_string(p.j) +
                                  " is not a pair of this chunk's frames and window (a chunk of another capture?)");
      found[i->second].push_back(std::move(p));
    }
  }
  return found;
}

}  // namespace

std::string MatchSettingsText(const MatchStageOptions& o) {
  std::ostringstream t;
  t << "# mgps match: the settings of the first pass\n"
    << "window " << o.window << "\nstop_after " << o.stop_after << "\n";
  return t.str() + PairSettingsText(o.pair);
}

std::string PairSettingsText(const FrameMatchOptions& p) {
  std::ostringstream t;
  t.precision(17);
  t << "ratio " << p.match.ratio << "\ncross_check " << p.match.cross_check << "\nkdtree_min_features "
    << p.kdtree_min_features << "\nkdtree_trees " << p.kdtree_trees << "\nkdtree_checks " << p.kdtree_checks
    << "\nmax_features " << p.max_features << "\nransac_threshold " << p.ransac.threshold
    << "\nransac_max_iterations " << p.ransac.max_iterations << "\nransac_confidence " << p.ransac.confidence
    << "\nransac_min_inliers " << p.ransac.min_inliers << "\nransac_seed " << p.ransac.seed
    << "\nransac_min_scale " << p.ransac.min_scale << "\nransac_max_scale " << p.ransac.max_scale
    << "\nmin_inliers " << p.min_inliers << "\nmax_rms " << p.max_rms << "\nmin_inlier_ratio "
    << p.min_inlier_ratio << "\nmin_overlap " << p.min_overlap << "\n";
  return t.str();
}

std::string FeatureSettingsTagLine(const std::string& work_dir) {
  const std::string features = WorkDir(work_dir).FeatureSettings();
  return "features_settings_tag " +
         (fs::exists(features) ? std::to_string(FeatureSettingsTag(ReadFileBytes(features))) : std::string("none")) +
         "\n";
}

MatchStageSummary MatchSequence(const Capture& capture, const MatchStageOptions& options,
                                const ProgressCallback& progress) {
  if (!options.Check()) throw UsageError("match: invalid options (see message above)");
  const std::string& work_dir = options.work;
  const auto start = std::chrono::steady_clock::now();
  // OpenCV single-threaded over both passes: the frames are the parallel unit.
  const SingleThreadedOpenCv cv_threads;
  MatchStageSummary result =
      FinishSequence(capture, work_dir, options,
                     FirstPass(capture, work_dir, options, FrameChunk{0, capture.frames.size()}, progress));
  result.seconds = SecondsSince(start);
  return result;
}

MatchStageSummary MatchChunk(const Capture& capture, const MatchStageOptions& options,
                             const ProgressCallback& progress) {
  if (!options.Check()) throw UsageError("match: invalid options (see message above)");
  const std::string& work_dir = options.work;
  if (options.frames.whole() || options.frames.chunk < 0) throw UsageError("match: MatchChunk needs a chunk");
  const auto start = std::chrono::steady_clock::now();
  const SingleThreadedOpenCv cv_threads;
  const FrameChunk chunk = ChunkOfFrames(capture.frames.size(), options.frames.chunks, options.frames.chunk);
  MatchStageSummary result;
  result.pairs.kind = PairKind::kSequential;
  const int n = static_cast<int>(capture.frames.size());
  std::vector<std::vector<FramePair>> found = FirstPass(capture, work_dir, options, chunk, progress);
  for (size_t k = 0; k < found.size(); ++k) {
    // Tried: the window up to the stop, as FinishSequence counts the first pass.
    const int a = static_cast<int>(chunk.begin + k);
    int accepted = 0;
    for (int b = a + 1; b < std::min(n, a + 1 + options.window); ++b) {
      ++result.tried;
      for (const FramePair& p : found[k]) accepted += p.j == capture.frames[b].index;
      if (options.stop_after > 0 && accepted >= options.stop_after) break;
    }
    for (FramePair& p : found[k]) result.pairs.pairs.push_back(std::move(p));
  }
  result.seconds = SecondsSince(start);
  return result;
}

MatchStageSummary RunMatchStage(const MatchStageOptions& options, const StageProgress& progress) {
  if (!options.Check()) throw UsageError("match: invalid options (see message above)");
  const Capture capture = ReadCapture(options.capture);
  const std::string& work_dir = options.work;
  const WorkDir work(work_dir);
  if (!options.frames.whole() && !options.merge) {
    MatchStageSummary r = MatchChunk(capture, options, progress.Loop("frames"));
    r.frames = ChunkOfFrames(capture.frames.size(), options.frames.chunks, options.frames.chunk).size();
    const std::string path = work.SequentialChunkPairs(options.frames.chunks, options.frames.chunk);
    std::error_code ec;
    fs::create_directories(fs::path(path).parent_path(), ec);
    if (ec) throw FileError(fs::path(path).parent_path().string(), "cannot create folder: " + ec.message());
    // The settings last, so that they stand beside pairs made with them only (the merge refuses a
    // chunk without them: an interrupted rerun with other settings).
    fs::remove(SettingsPath(path), ec);
    WritePairs(path, r.pairs);
    WriteFileAtomic(SettingsPath(path), ChunkSettingsText(options, work_dir));
    return r;
  }
  MatchStageSummary r;
  if (options.merge) {
    const auto start = std::chrono::steady_clock::now();
    const SingleThreadedOpenCv cv_threads;
    r = FinishSequence(capture, work_dir, options, ReadChunks(capture, work_dir, options));
    r.seconds = SecondsSince(start);
  } else {
    r = MatchSequence(capture, options, progress.Loop("frames"));
  }
  r.frames = capture.frames.size();
  WritePairs(work.SequentialPairs(), r.pairs);
  WritePoseTable(work.InitialPoses(), r.initial_poses,
                 {"mgps match: poses chained through the sequential pairs (maximum spanning tree)",
                  "components: " + std::to_string(r.components)});
  return r;
}

}  // namespace mgps
