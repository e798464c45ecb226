// TUM trajectories: written and read back, and malformed files refused with their line.
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "core/binary_io.h"
#include "core/error.h"
#include "datasets/trajectory.h"

namespace mgps {
namespace {
namespace fs = std::filesystem;

TEST(Tum, RoundTripsCameraPoses) {
  std::vector<TrajectoryPose> poses;
  for (int k = 0; k < 5; ++k)
    poses.push_back(CameraPose(0.25 * k, Rigid2(-3.0 + 1.4 * k, 1000.0 * k - 200, 37.5 * k), 640, 480));
  // The camera is at the frame centre.
  EXPECT_LT((poses[0].centre_px - Rigid2(-3.0, -200, 0) * Eigen::Vector2d(319.5, 239.5)).norm(), 1e-9);
  const fs::path p = fs::temp_directory_path() / ("mgps_tum_" + std::to_string(::getpid()) + ".tum");
  WriteFileAtomic(p.string(), TumText(poses, 0.16, "test"));
  const std::vector<TrajectoryPose> back = ReadTum(p.string(), 0.16);
  ASSERT_EQ(back.size(), poses.size());
  for (size_t k = 0; k < poses.size(); ++k) {
    EXPECT_NEAR(back[k].time_s, poses[k].time_s, 1e-6);
    EXPECT_LT((back[k].centre_px - poses[k].centre_px).norm(), 1e-5);  // 1e-9 m written
    EXPECT_LT(std::abs(std::remainder(back[k].theta - poses[k].theta, 2 * M_PI)), 1e-9);
  }
  for (const char* bad : {"0 1 2 0 0 0 0\n", "0 1 2 0 0 0 0 1 9\n", "0 1 2 0 0 0 0.5 0.5\n", "0 1 2 0 0.7071067811865476 0 0 0.7071067811865476\n",
                          "0 nan 2 0 0 0 0 1\n"}) {
    std::ofstream(p) << "# ok\n0 0 0 0 0 0 0 1\n" << bad;
    try {
      ReadTum(p.string(), 0.16);
      ADD_FAILURE() << "accepted: " << bad;
    } catch (const FileError& e) {
      EXPECT_NE(std::string(e.what()).find(":3"), std::string::npos) << e.what();
    }
  }
  fs::remove(p);
}

}  // namespace
}  // namespace mgps
