// A hand-made capture for the tests of the capture files and their readers: no images, exact
// and simple truth.
#pragma once

#include <string>

#include "datasets/capture.h"

namespace mgps::testing {

// n 64 x 48 frames at `dir` (capture `name`, asphalt, synthetic truth, a geo anchor); frame i is
// frames/f<i>.png, 1 ms after the one before, with truth Rigid2(0.1 i, 10 i, -3.5 i) at scale
// 1 + scale_step i. Nothing is written.
inline Capture NumberedCapture(const std::string& dir, const std::string& name, int n, double scale_step) {
  Capture c;
  c.dir = dir;
  c.info.name = name;
  c.info.texture = "asphalt";
  c.info.truth_source = "synthetic";
  c.info.camera = CameraModel::Nominal(64, 48, 0.16, 260);
  c.info.geo_anchor = GeoAnchor{40.35, -74.65, 30.0, 12.5};
  for (int i = 0; i < n; ++i) {
    FrameRecord f;
    f.index = i;
    f.file = "frames/f" + std::to_string(i) + ".png";
    f.timestamp_us = 1000 * i;
    f.has_truth = true;
    f.truth_map_from_frame = Rigid2(0.1 * i, 10.0 * i, -3.5 * i);
    f.truth_scale = 1.0 + scale_step * i;
    c.frames.push_back(f);
  }
  return c;
}

}  // namespace mgps::testing
