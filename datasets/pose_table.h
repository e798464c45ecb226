// A table of frame poses in CSV: initial (chained) poses, region poses and the final poses.csv.
//
// Columns start index,x,y,theta (map_from_frame: frame pixel p lands at R(theta) p + (x, y), map
// pixels); then component (connected map the frame belongs to), region (the region it was
// taken from, -1 if none), residual (RMS of its correspondence residuals, px; -1 if unknown) and
// scale (estimated relative frame scale, camera-height change; 1 = nominal): with it the frame
// pixel p lands at scale R(theta) p + (x, y).
// Lines starting with '#' are comments.
#pragma once

#include <string>
#include <vector>

#include "core/rigid2.h"
#include "datasets/capture.h"

namespace mgps {

struct FramePose {
  FrameId index = 0;
  Rigid2 map_from_frame;
  int component = 0;
  int region = -1;
  double residual = -1.0;
  double scale = 1.0;

  // map_from_frame with the frame's scale.
  Sim2 Similarity() const { return Sim2(scale, map_from_frame.theta, map_from_frame.t); }
};

// Writes atomically; `comment` lines (without '#') go first.
void WritePoseTable(const std::string& path, const std::vector<FramePose>& poses,
                    const std::vector<std::string>& comment = {});
// Columns are bound by the header's names (any order; index,x,y,theta required, the others
// default to 0, -1, -1, 1). Throws FileError naming the file and line for a missing file, a
// missing column, a row of the wrong width, a non-finite number, |x| or |y| beyond
// kMaxCoordinatePx, a scale outside (0, 100], a negative or fractional index, or a duplicate
// index.
std::vector<FramePose> ReadPoseTable(const std::string& path);

}  // namespace mgps
