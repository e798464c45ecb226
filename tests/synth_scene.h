// Small synthetic scenes for the tests: the generator's options of one, and its ground truth as
// a pose table (the map poses of a test that does not run the mapping stages).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "datasets/pose_table.h"
#include "simulation/synth.h"

namespace mgps::testing {

// `texture` ground of area_width_m x area_height_m metres seen in width x height frames (at the
// generator's default 0.16 mm per pixel), `seed`, 2 threads; everything else the defaults.
inline SynthOptions SceneOptions(const std::string& texture, int width, int height, double area_width_m,
                                 double area_height_m, uint64_t seed) {
  SynthOptions o;
  o.texture = texture;
  o.width = width;
  o.height = height;
  o.area_width_m = area_width_m;
  o.area_height_m = area_height_m;
  o.seed = seed;
  o.threads = 2;
  return o;
}

// Every frame's truth as a pose table row (component 0).
inline std::vector<FramePose> TruthPoseTable(const Capture& capture) {
  std::vector<FramePose> poses;
  for (const FrameRecord& f : capture.frames) {
    FramePose p;
    p.index = f.index;
    p.map_from_frame = f.truth_map_from_frame;
    p.scale = f.truth_scale;
    poses.push_back(p);
  }
  return poses;
}

}  // namespace mgps::testing
