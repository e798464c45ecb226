#include "eval/conditions.h"

#include <cmath>
#include <stdexcept>

namespace mgps {

const std::vector<std::pair<std::string, std::string>>& ConditionNames() {
  static const std::vector<std::pair<std::string, std::string>> names = {
      {"clean", "clean"},           {"height", "height >= 2%"}, {"tilt", "tilt >= 1 deg"},
      {"motion_blur", "motion blur"}, {"defocus", "defocus"},    {"occluders", "occluders"},
      {"shadow", "shadow"},         {"jpeg", "JPEG"}};
  return names;
}

bool FrameHasCondition(const FrameRecord& f, const std::string& name) {
  const FrameConditions& c = f.conditions;
  // Comparisons with NaN are false: an unrecorded condition is absent.
  if (name == "height") return f.has_truth && std::abs(f.truth_scale - 1.0) >= kHeightChange - 1e-12;
  if (name == "tilt") return c.tilt_deg >= kTiltDeg;
  if (name == "motion_blur") return c.motion_blur_px > 0;
  if (name == "defocus") return c.defocus_px > 0;
  if (name == "occluders") return c.occluder_fraction > 0;
  if (name == "shadow") return c.shadow > 0;
  if (name == "jpeg") return c.jpeg_quality > 0;
  if (name == "clean") {
    for (const auto& [other, title] : ConditionNames())
      if (other != "clean" && FrameHasCondition(f, other)) return false;
    return true;
  }
  throw std::invalid_argument("FrameHasCondition: unknown condition '" + name + "'");
}

std::vector<ConditionSuccess> TallyConditions(const std::vector<const FrameRecord*>& frames,
                                              const std::vector<bool>& correct,
                                              const std::vector<bool>& protocol_pass) {
  std::vector<ConditionSuccess> out;
  const FrameRecord unknown;
  for (const auto& [name, title] : ConditionNames()) {
    ConditionSuccess s;
    s.name = name;
    s.title = title;
    for (size_t i = 0; i < frames.size(); ++i) {
      if (!FrameHasCondition(frames[i] ? *frames[i] : unknown, name)) continue;
      ++s.frames;
      s.correct += correct[i];
      s.protocol_pass += protocol_pass[i];
    }
    out.push_back(s);
  }
  return out;
}

}  // namespace mgps
