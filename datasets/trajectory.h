// Trajectories in the TUM format that evo (evo_ape, evo_traj) and other tools read: one line per
// pose, "timestamp tx ty tz qx qy qz qw", seconds and metres, '#' comments. mgps writes the map
// plane as z = 0 (x, y in metres from map pixels at mm_per_px) and the heading theta as a
// rotation about z (qz = sin(theta / 2), qw = cos(theta / 2)).
#pragma once

#include <string>
#include <vector>

#include "core/rigid2.h"

namespace mgps {

// Where the camera is: its frame centre's map position and the frame's heading.
struct TrajectoryPose {
  double time_s = 0;
  Eigen::Vector2d centre_px = Eigen::Vector2d::Zero();
  double theta = 0;
};

// The pose of a frame of the given size (map_from_frame of poses.csv / results.csv).
TrajectoryPose CameraPose(double time_s, const Rigid2& map_from_frame, int width, int height);

// The TUM text of the poses, metres at mm_per_px.
std::string TumText(const std::vector<TrajectoryPose>& poses, double mm_per_px, const std::string& comment = "");
// Reads it back (map px at mm_per_px); throws FileError("FILE:LINE", ...) for a malformed line, a
// non-unit quaternion or a rotation off the z axis.
std::vector<TrajectoryPose> ReadTum(const std::string& path, double mm_per_px);

}  // namespace mgps
