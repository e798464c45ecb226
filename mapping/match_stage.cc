#include "mapping/match_stage.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <filesystem>
#include <iostream>
#include <mutex>
#include <optional>
#include <set>

#include <opencv2/core/utility.hpp>

#include "core/error.h"
#include "core/options.h"
#include "core/parallel.h"
#include "datasets/work_dir.h"
#include "mapping/match_graph.h"

namespace mgps {
namespace fs = std::filesystem;

bool MatchStageOptions::Check() const {
  if (window < 1) return OptionError("match: window must be >= 1");
  if (stop_after < 0) return OptionError("match: stop-after must be >= 0");
  if (threads < 0) return OptionError("match: threads must be >= 0");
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

MatchStageResult MatchSequence(const Capture& capture, const std::string& work_dir,
                               const MatchStageOptions& options, const ProgressCallback& progress) {
  if (!options.Check()) throw UsageError("match: invalid options (see message above)");
  const auto start = std::chrono::steady_clock::now();
  const int n = static_cast<int>(capture.frames.size());
  const int w = capture.info.camera.width, h = capture.info.camera.height;
  MatchStageResult result;
  result.pairs.kind = PairKind::kSequential;
  std::vector<std::vector<FramePair>> found(n);
  std::atomic<size_t> tried{0};
  // OpenCV single-threaded over both passes: the frames are the parallel unit.
  const SingleThreadedOpenCv cv_threads;
  {
    ParallelForWithProgress(n, options.threads, progress, [&](size_t a) {
      const FrameRecord& fi = capture.frames[a];
      const FeatureSet features_i = LoadFrameFeatures(work_dir, fi);
      for (int b = static_cast<int>(a) + 1; b < std::min(n, static_cast<int>(a) + 1 + options.window); ++b) {
        const FrameRecord& fj = capture.frames[b];
        const FeatureSet features_j = LoadFrameFeatures(work_dir, fj);
        ++tried;
        auto pair = MatchFramePair(fi.index, fj.index, features_i, features_j, w, h,
                                   PairKind::kSequential, options.pair);
        if (pair) found[a].push_back(std::move(*pair));
        if (options.stop_after > 0 && static_cast<int>(found[a].size()) >= options.stop_after) break;
      }
    });
  }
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
    std::vector<std::optional<FramePair>> extra_found(extra.size());
    {
      ParallelFor(extra.size(), options.threads, [&](size_t e) {
        const FrameRecord& fi = capture.frames[extra[e].first];
        const FrameRecord& fj = capture.frames[extra[e].second];
        ++tried;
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
  result.tried = tried;
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return result;
}

MatchStageResult RunMatchStage(const Capture& capture, const std::string& work_dir,
                               const MatchStageOptions& options, const ProgressCallback& progress) {
  MatchStageResult r = MatchSequence(capture, work_dir, options, progress);
  WritePairs(WorkDir(work_dir).SequentialPairs(), r.pairs);
  WritePoseTable(WorkDir(work_dir).InitialPoses(), r.initial_poses,
                 {"mgps match: poses chained through the sequential pairs (maximum spanning tree)",
                  "components: " + std::to_string(r.components)});
  return r;
}

}  // namespace mgps
