#include "stitching/regions.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <iostream>
#include <sstream>
#include <unordered_map>

#include "core/binary_io.h"
#include "core/error.h"
#include "core/options.h"
#include "mapping/match_graph.h"

namespace mgps {
namespace fs = std::filesystem;

bool RegionOptions::Check() const {
  if (regions < 1) return OptionError("regions: regions must be >= 1");
  if (overlap_sweeps < 1)
    return OptionError("regions: overlap-sweeps must be >= 1 (regions must share frames to be linked)");
  return true;
}

std::vector<std::vector<FrameId>> DetectSweeps(const Capture& capture,
                                               const std::vector<FramePose>& poses) {
  const auto pose = PoseMap(poses);
  std::vector<std::vector<FrameId>> sweeps;
  double heading = 0;
  int component = -2;
  const Eigen::Vector2d c(capture.info.camera.cx, capture.info.camera.cy);
  Eigen::Vector2d last = Eigen::Vector2d::Zero(), direction = Eigen::Vector2d::Zero();
  for (const FrameRecord& f : capture.frames) {
    auto it = pose.find(f.index);
    bool start = sweeps.empty();
    if (it != pose.end()) {
      const FramePose& p = it->second;
      const Eigen::Vector2d centre = p.map_from_frame * c;
      if (p.component != component && component != -2) start = true;
      // A sweep ends where the camera turns round, or where it drives back the way it came
      // without turning (a sweep driven backwards keeps its heading).
      if (component != -2 && p.component == component &&
          AngleDistance(p.map_from_frame.theta, heading) > M_PI / 2)
        start = true;
      if (!start && component == p.component && (centre - last).norm() > 1e-6) {
        const Eigen::Vector2d step = (centre - last).normalized();
        if (direction.isZero()) direction = step;
        else if (step.dot(direction) < -0.5) start = true;
      }
      if (start || component == -2) heading = p.map_from_frame.theta, direction.setZero();
      component = p.component;
      last = centre;
    }
    if (start) sweeps.emplace_back();
    sweeps.back().push_back(f.index);
  }
  return sweeps;
}

std::vector<Region> PartitionRegions(const Capture& capture, const std::vector<FramePose>& poses,
                                     const RegionOptions& options) {
  if (!options.Check()) throw UsageError("regions: invalid options (see message above)");
  std::vector<std::vector<FrameId>> units = DetectSweeps(capture, poses);
  const int r = options.regions;
  if (static_cast<int>(units.size()) < 2 * r && r > 1) {
    // Too few sweeps: runs of frames, four per region.
    units.clear();
    const size_t n = capture.frames.size();
    const size_t run = std::max<size_t>(1, (n + 4 * r - 1) / (4 * r));
    for (size_t k = 0; k < n; ++k) {
      if (k % run == 0) units.emplace_back();
      units.back().push_back(capture.frames[k].index);
    }
  }
  const int nu = static_cast<int>(units.size());
  const int nr = std::max(1, std::min(r, nu));
  // Balanced cut of the units by frame count.
  std::vector<size_t> prefix(nu + 1, 0);
  for (int u = 0; u < nu; ++u) prefix[u + 1] = prefix[u] + units[u].size();
  std::vector<int> cut(nr + 1, 0);
  cut[nr] = nu;
  for (int k = 1; k < nr; ++k) {
    const double target = double(prefix[nu]) * k / nr;
    int u = cut[k - 1] + 1;
    while (u < nu - (nr - k) && prefix[u] < target) ++u;
    cut[k] = u;
  }
  std::vector<Region> regions(nr);
  for (int k = 0; k < nr; ++k) {
    Region& reg = regions[k];
    reg.id = k;
    const int a = std::max(0, cut[k] - (k > 0 ? options.overlap_sweeps : 0));
    const int b = std::min(nu, cut[k + 1] + (k + 1 < nr ? options.overlap_sweeps : 0));
    for (int u = a; u < b; ++u) reg.frames.insert(reg.frames.end(), units[u].begin(), units[u].end());
    for (int u = cut[k]; u < cut[k + 1]; ++u) reg.core.insert(reg.core.end(), units[u].begin(), units[u].end());
  }
  return regions;
}

namespace {
constexpr char kRegionMagic[8] = {'M', 'G', 'P', 'S', 'R', 'E', 'G', 'P'};
}

void WriteRegionPoses(const std::string& path, const RegionPoses& region) {
  ByteWriter w;
  w.Put<int32_t>(region.region);
  w.Put<int32_t>(region.num_regions);
  w.Put<uint32_t>(static_cast<uint32_t>(region.poses.size()));
  w.Put<uint32_t>(static_cast<uint32_t>(region.rejected_pairs.size()));
  for (size_t k = 0; k < region.poses.size(); ++k) {
    const FramePose& p = region.poses[k];
    w.Put<int32_t>(p.index);
    w.Put<int32_t>(p.component);
    w.Put<uint32_t>(k < region.core.size() && region.core[k] ? 1u : 0u);
    w.Put<double>(p.map_from_frame.t.x());
    w.Put<double>(p.map_from_frame.t.y());
    w.Put<double>(p.map_from_frame.theta);
    w.Put<double>(p.residual);
    w.Put<double>(p.scale);
  }
  for (const auto& pr : region.rejected_pairs) {
    w.Put<int32_t>(pr.first);
    w.Put<int32_t>(pr.second);
  }
  WriteBinaryFile(path, kRegionMagic, 1, w.bytes());
  std::ostringstream t;
  t << "# mgps region " << region.region << " of " << region.num_regions
    << ": region_from_frame; component = connected part in the region; rejected pairs:";
  for (const auto& pr : region.rejected_pairs) t << " " << pr.first << "-" << pr.second;
  t << "\nindex,x,y,theta,component,region,residual,scale,core\n";
  char line[256];
  for (size_t k = 0; k < region.poses.size(); ++k) {
    const FramePose& p = region.poses[k];
    std::snprintf(line, sizeof(line), "%d,%.6f,%.6f,%.12f,%d,%d,%.4f,%.8f,%d\n", p.index,
                  p.map_from_frame.t.x(), p.map_from_frame.t.y(), p.map_from_frame.theta,
                  p.component, region.region, p.residual, p.scale, region.core[k] ? 1 : 0);
    t << line;
  }
  WriteFileAtomic(path + ".csv", t.str());
}

RegionPoses ReadRegionPoses(const std::string& path) {
  if (!fs::exists(path)) throw FileError(path, "no such file (run mgps optimize for this region)");
  const std::string payload = ReadBinaryFile(path, kRegionMagic, 1, 1);
  ByteReader r(path, payload.data(), payload.size());
  RegionPoses region;
  region.region = r.Get<int32_t>();
  region.num_regions = r.Get<int32_t>();
  const uint32_t n = r.Get<uint32_t>();
  const uint32_t nr = r.Get<uint32_t>();
  if (n > r.remaining() / 52 || nr > r.remaining() / 8) throw FileError(path, "counts exceed the file size");
  for (uint32_t k = 0; k < n; ++k) {
    FramePose p;
    p.index = r.Get<int32_t>();
    p.component = r.Get<int32_t>();
    const bool core = r.Get<uint32_t>() != 0;
    const double x = r.Get<double>(), y = r.Get<double>(), theta = r.Get<double>();
    p.map_from_frame = Rigid2(theta, x, y);
    p.residual = r.Get<double>();
    p.scale = r.Get<double>();
    if (!(p.scale > 0)) throw FileError(path, "frame " + std::to_string(p.index) + " has a bad scale");
    p.region = region.region;
    region.poses.push_back(p);
    region.core.push_back(core);
  }
  for (uint32_t k = 0; k < nr; ++k) {
    const int32_t i = r.Get<int32_t>();
    const int32_t j = r.Get<int32_t>();
    region.rejected_pairs.emplace_back(i, j);
  }
  if (r.remaining()) throw FileError(path, "trailing bytes");
  return region;
}


}  // namespace mgps
