// Success per imaging condition: the test frames of a hard-day session (frames.csv condition
// columns, datasets/capture.h FrameConditions) grouped by the condition they had, with the
// success rate of each group, so a run shows which conditions hurt localization.
#pragma once

#include <string>
#include <vector>

#include "datasets/capture.h"

namespace mgps {

// A frame counts under a condition when (NaN = not recorded = absent):
//   height       |gt_scale - 1| >= kHeightChange (camera height 2% or more off nominal)
//   tilt         tilt_deg >= kTiltDeg
//   motion_blur  motion_blur_px > 0       defocus    defocus_px > 0
//   occluders    occluder_fraction > 0    shadow     shadow > 0
//   jpeg         jpeg_quality > 0
//   clean        none of the above
// A frame may count under several conditions.
constexpr double kHeightChange = 0.02;
constexpr double kTiltDeg = 1.0;

struct ConditionSuccess {
  // Key ("clean", "height", ...) and the column title of reports ("height >= 2%", ...).
  std::string name;
  std::string title;
  size_t frames = 0;
  // Correct frames: truly correct where the queries have truth, else passing the protocol.
  size_t correct = 0;
  // Frames passing the paper's protocol.
  size_t protocol_pass = 0;
  double success_rate() const { return frames ? double(correct) / frames : 0.0; }
};

// The condition keys and titles, in report order.
const std::vector<std::pair<std::string, std::string>>& ConditionNames();

// Whether a frame counts under condition `name` (one of ConditionNames()).
bool FrameHasCondition(const FrameRecord& frame, const std::string& name);

// Tallies frames[i] (may be null: counts as clean with unknown conditions) with its outcome
// correct[i] / protocol_pass[i]. One entry per ConditionNames(), in that order.
std::vector<ConditionSuccess> TallyConditions(const std::vector<const FrameRecord*>& frames,
                                              const std::vector<bool>& correct,
                                              const std::vector<bool>& protocol_pass);

}  // namespace mgps
