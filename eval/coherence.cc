#include "eval/coherence.h"
#include "core/options.h"
#include "core/stats.h"

#include <algorithm>
#include <iostream>

namespace mgps {

bool CoherenceOptions::Check() const {
  if (!(jump_factor > 1) || !(min_jump_px >= 0) || window < 1)
    return OptionError("coherence: jump-factor must be > 1, min-jump-px >= 0, window >= 1");
  return true;
}

std::vector<Coherence> CheckCoherence(const std::vector<std::optional<Rigid2>>& poses,
                                      const Eigen::Vector2d& centre, const CoherenceOptions& options) {
  const int n = static_cast<int>(poses.size());
  std::vector<Eigen::Vector2d> at(n);
  for (int i = 0; i < n; ++i)
    if (poses[i]) at[i] = *poses[i] * centre;
  // Median step between consecutive localized frames, per frame of index gap.
  std::vector<double> steps;
  int last = -1;
  for (int i = 0; i < n; ++i) {
    if (!poses[i]) continue;
    if (last >= 0 && i - last <= options.window) steps.push_back((at[i] - at[last]).norm() / (i - last));
    last = i;
  }
  std::vector<Coherence> out(n, Coherence::kUnknown);
  if (steps.empty()) return out;
  const double median_step = UpperMedian(std::move(steps));
  auto limit = [&](int gap) { return std::max(options.min_jump_px, options.jump_factor * median_step * gap); };
  auto neighbour = [&](int i, int dir) {
    for (int k = 1; k <= options.window; ++k) {
      const int j = i + dir * k;
      if (j < 0 || j >= n) return -1;
      if (poses[j]) return j;
    }
    return -1;
  };
  for (int i = 0; i < n; ++i) {
    if (!poses[i]) continue;
    const int a = neighbour(i, -1), b = neighbour(i, +1);
    if (a < 0 && b < 0) continue;
    const bool far_a = a >= 0 && (at[i] - at[a]).norm() > limit(i - a);
    const bool far_b = b >= 0 && (at[i] - at[b]).norm() > limit(b - i);
    if (a >= 0 && b >= 0) {
      // A jump only if the neighbours agree with each other; otherwise the neighbour is the odd one.
      const bool neighbours_agree = (at[a] - at[b]).norm() <= limit(b - a);
      out[i] = far_a && far_b && neighbours_agree ? Coherence::kJump : Coherence::kCoherent;
    } else {
      // One neighbour only: a jump cannot be pinned on either; flag it on both ends alike.
      out[i] = (far_a || far_b) ? Coherence::kJump : Coherence::kCoherent;
    }
  }
  return out;
}

}  // namespace mgps
