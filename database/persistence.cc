#include "database/persistence.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <iostream>
#include <numeric>
#include <unordered_map>

#include "core/options.h"
#include "core/parallel.h"
#include "database/map_database.h"

namespace mgps {
namespace {

struct Candidate {
  float x, y, scale;
  int image;
  int keypoint;
  uint8_t descriptor[128];
};

int64_t GridKey(int64_t i, int64_t j) { return (j << 32) ^ (i & 0xffffffffll); }

}  // namespace

bool PersistenceOptions::Check() const {
  if (candidates < 1) return OptionError("persistence: candidates must be >= 1");
  if (!(position_tolerance_px > 0 && position_tolerance_scale >= 0 && max_scale_ratio >= 1 &&
        max_descriptor_distance > 0)) {
    std::cerr << "persistence: tolerances must be positive\n";
    return false;
  }
  return true;
}

std::vector<std::vector<int>> CountRedetections(const std::vector<DatabaseSource>& sources,
                                                const FeatureLoader& load,
                                                const PersistenceOptions& options, int threads) {
  std::vector<std::vector<Candidate>> per_image(sources.size());
  std::vector<std::vector<int>> counts(sources.size());
  ParallelFor(sources.size(), threads, [&](size_t i) {
    const FeatureSet f = load(i);
    counts[i].assign(f.size(), 0);
    std::vector<int> order(f.size());
    std::iota(order.begin(), order.end(), 0);
    std::stable_sort(order.begin(), order.end(),
                     [&](int a, int b) { return f.keypoints[a].response > f.keypoints[b].response; });
    if (static_cast<int>(order.size()) > options.candidates) order.resize(options.candidates);
    const Sim2& m = sources[i].map_from_frame;
    for (int k : order) {
      if (f.dim() != 128) break;
      const Keypoint& kp = f.keypoints[k];
      const Eigen::Vector2d p = m * Eigen::Vector2d(kp.x, kp.y);
      Candidate c;
      c.x = static_cast<float>(p.x());
      c.y = static_cast<float>(p.y());
      c.scale = static_cast<float>(m.scale * kp.scale);
      c.image = static_cast<int>(i);
      c.keypoint = k;
      const float* d = f.descriptors.ptr<float>(k);
      for (int j = 0; j < 128; ++j) c.descriptor[j] = static_cast<uint8_t>(std::clamp(std::lround(d[j] * 512.0f), 0L, 255L));
      per_image[i].push_back(c);
    }
  });
  // A grid over the map of cells as wide as the largest tolerance considered for a point.
  const double cell = 8.0;
  std::unordered_map<int64_t, std::vector<const Candidate*>> grid;
  for (const auto& list : per_image)
    for (const Candidate& c : list)
      grid[GridKey(static_cast<int64_t>(std::floor(c.x / cell)), static_cast<int64_t>(std::floor(c.y / cell)))].push_back(&c);
  const double max_d2 = options.max_descriptor_distance * options.max_descriptor_distance * 512.0 * 512.0;
  ParallelFor(sources.size(), threads, [&](size_t i) {
    for (const Candidate& c : per_image[i]) {
      const double tol = options.position_tolerance_px + options.position_tolerance_scale * c.scale;
      const int64_t i0 = static_cast<int64_t>(std::floor((c.x - tol) / cell)), i1 = static_cast<int64_t>(std::floor((c.x + tol) / cell));
      const int64_t j0 = static_cast<int64_t>(std::floor((c.y - tol) / cell)), j1 = static_cast<int64_t>(std::floor((c.y + tol) / cell));
      std::vector<int> images;
      for (int64_t gj = j0; gj <= j1; ++gj)
        for (int64_t gi = i0; gi <= i1; ++gi) {
          const auto it = grid.find(GridKey(gi, gj));
          if (it == grid.end()) continue;
          for (const Candidate* o : it->second) {
            if (o->image == c.image) continue;
            const double dx = o->x - c.x, dy = o->y - c.y;
            if (dx * dx + dy * dy > tol * tol) continue;
            const double ratio = o->scale > c.scale ? o->scale / c.scale : c.scale / o->scale;
            if (ratio > options.max_scale_ratio) continue;
            double d2 = 0;
            for (int j = 0; j < 128; ++j) {
              const double v = static_cast<double>(o->descriptor[j]) - c.descriptor[j];
              d2 += v * v;
            }
            if (d2 <= max_d2) images.push_back(o->image);
          }
        }
      std::sort(images.begin(), images.end());
      counts[i][c.keypoint] = static_cast<int>(std::unique(images.begin(), images.end()) - images.begin());
    }
  });
  return counts;
}

}  // namespace mgps
