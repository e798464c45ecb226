#include "stitching/optimize_stage.h"

#include <algorithm>
#include <filesystem>
#include <iostream>
#include <set>
#include <unordered_set>

#include "core/error.h"
#include "core/options.h"
#include "datasets/work_dir.h"
#include "mapping/match_graph.h"
#include "mapping/match_stage.h"

namespace mgps {
namespace fs = std::filesystem;

bool OptimizeStageOptions::Check() const {
  if (capture.empty() || work.empty()) return OptionError("optimize: the capture and work folders are required");
  if (region < -1) return OptionError("optimize: region must be -1 (all) or a region number");
  if (region >= regions.regions) {
    std::cerr << "optimize: region " << region << " does not exist with --regions " << regions.regions << "\n";
    return false;
  }
  return regions.Check() && bundle.Check();
}

std::vector<FramePair> LoadAllPairs(const std::string& work_dir, bool use_loops) {
  std::vector<FramePair> pairs = ReadPairs(WorkDir(work_dir).SequentialPairs()).pairs;
  if (use_loops) {
    const std::string path = WorkDir(work_dir).LoopPairs();
    if (!fs::exists(path)) throw FileError(path, "no such file (run mgps loops, or pass --no-use-loops)");
    PairsFile loops = ReadPairs(path);
    // Sequential pairs that loop closure overruled (a wrong pair across a bridge) go.
    std::set<std::pair<FrameId, FrameId>> overruled(loops.overruled.begin(), loops.overruled.end());
    pairs.erase(std::remove_if(pairs.begin(), pairs.end(),
                               [&](const FramePair& p) { return overruled.count({p.i, p.j}) > 0; }),
                pairs.end());
    for (FramePair& p : loops.pairs) pairs.push_back(std::move(p));
  }
  return pairs;
}

RegionSolve OptimizeRegion(const Region& region, int num_regions, const std::vector<FramePair>& pairs,
                           const BundleOptions& options) {
  std::unordered_set<FrameId> in(region.frames.begin(), region.frames.end());
  std::vector<const FramePair*> mine;
  for (const FramePair& p : pairs)
    if (in.count(p.i) && in.count(p.j)) mine.push_back(&p);
  const MatchGraph graph = MatchGraph::Build(region.frames, mine);
  BundleSetup setup;
  for (const FramePose& p : ChainPoses(graph)) setup.initial[p.index] = p.map_from_frame;
  setup.pairs = mine;
  RegionSolve solve;
  solve.pairs = mine.size();
  solve.bundle = SolveBundle(setup, options);
  std::unordered_set<FrameId> core(region.core.begin(), region.core.end());
  solve.poses.region = region.id;
  solve.poses.num_regions = num_regions;
  for (FrameId f : region.frames) {
    auto it = solve.bundle.poses.find(f);
    if (it == solve.bundle.poses.end()) continue;
    FramePose p;
    p.index = f;
    p.map_from_frame = it->second;
    p.scale = solve.bundle.scales.at(f);
    p.component = solve.bundle.part.at(f);
    p.region = region.id;
    p.residual = solve.bundle.node_rms.at(f);
    solve.poses.poses.push_back(p);
    solve.poses.core.push_back(core.count(f) > 0);
  }
  for (size_t k = 0; k < mine.size(); ++k)
    if (solve.bundle.rejected[k]) solve.poses.rejected_pairs.emplace_back(mine[k]->i, mine[k]->j);
  return solve;
}

OptimizeStageSummary RunOptimizeStage(const OptimizeStageOptions& options, const StageProgress&) {
  if (!options.Check()) throw UsageError("optimize: invalid options (see message above)");
  const Capture capture = ReadCapture(options.capture);
  const std::string& work_dir = options.work;
  const std::vector<FramePair> pairs = LoadAllPairs(work_dir, options.use_loops);
  const std::vector<FramePose> initial = ReadPoseTable(WorkDir(work_dir).InitialPoses());
  const std::vector<Region> regions = PartitionRegions(capture, initial, options.regions);
  OptimizeStageSummary summary;
  std::vector<RegionSolve>& out = summary.regions;
  for (const Region& r : regions) {
    if (options.region >= 0 && r.id != options.region) continue;
    out.push_back(OptimizeRegion(r, options.regions.regions, pairs, options.bundle));
    WriteRegionPoses(WorkDir(work_dir).RegionPoses(r.id), out.back().poses);
  }
  // Fewer regions than asked (a tiny capture): the missing ones are written empty so that the
  // Make targets and `mgps link --regions N` still find every file.
  for (int k = static_cast<int>(regions.size()); k < options.regions.regions; ++k) {
    if (options.region >= 0 && k != options.region) continue;
    RegionPoses empty;
    empty.region = k;
    empty.num_regions = options.regions.regions;
    WriteRegionPoses(WorkDir(work_dir).RegionPoses(k), empty);
    RegionSolve s;
    s.poses = empty;
    out.push_back(s);
  }
  return summary;
}

}  // namespace mgps
