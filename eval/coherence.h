// Temporal coherence of a localized sequence (paper, section "Evaluation"): consecutive frames
// of a sequence move little, so a pose that jumps away from both of its neighbours while they
// agree with each other is suspect.
#pragma once

#include <optional>
#include <vector>

#include "core/rigid2.h"

namespace mgps {

struct CoherenceOptions {
  // A step between neighbours is a jump when longer than this multiple of the sequence's median
  // step (robust to any capture speed) ...
  double jump_factor = 4.0;
  // ... and at least this many px (so a sequence of near-still frames does not flag noise).
  double min_jump_px = 60.0;
  // Neighbours are looked for up to this many frames away (unlocalized frames are skipped).
  int window = 3;

  bool Check() const;
};

enum class Coherence { kUnknown, kCoherent, kJump };

// One verdict per entry; unlocalized entries (nullopt) and entries without localized neighbours
// are kUnknown. centre: the frame point compared (frame px).
std::vector<Coherence> CheckCoherence(const std::vector<std::optional<Rigid2>>& poses,
                                      const Eigen::Vector2d& centre, const CoherenceOptions& options);

}  // namespace mgps
