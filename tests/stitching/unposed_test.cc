// Frames left without a pose: the blur test of their reason, the poses.csv comments that name
// them, and where the preview draws them.
#include <unistd.h>

#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "core/error.h"
#include "stitching/link.h"
#include "stitching/mosaic.h"

namespace mgps {
namespace {
namespace fs = std::filesystem;

TEST(FrameSharpness, ABlurredFrameIsLessThanHalfAsSharpWhateverItsExposure) {
  cv::Mat ground(240, 320, CV_8U);
  cv::RNG rng(7);
  rng.fill(ground, cv::RNG::NORMAL, 120, 30);
  cv::GaussianBlur(ground, ground, cv::Size(0, 0), 1.0);
  cv::Mat blurred, darker;
  cv::Mat kernel = cv::Mat::ones(1, 9, CV_32F) / 9.0f;  // 9 px of motion blur
  cv::filter2D(ground, blurred, -1, kernel);
  ground.convertTo(darker, -1, 0.6);
  const double sharp = FrameSharpness(ground);
  EXPECT_LT(FrameSharpness(blurred), 0.5 * sharp);
  EXPECT_NEAR(FrameSharpness(darker) / sharp, 1.0, 0.1);
}

TEST(ReadUnposedFrames, ReadsTheCommentsLinkWrites) {
  const fs::path p = fs::temp_directory_path() / ("mgps_unposed_" + std::to_string(::getpid()) + ".csv");
  std::ofstream(p) << "# mgps link\n# unposed frame 7: too few keypoints (3 < 15)\n# unposed frame 12: blurred (sharpness 0.21)\n"
                      "index,x,y,theta,component,region,residual,scale\n0,1,2,0,0,0,0.1,1\n";
  const std::vector<UnposedFrame> u = ReadUnposedFrames(p.string());
  ASSERT_EQ(u.size(), 2u);
  EXPECT_EQ(u[0].index, 7);
  EXPECT_EQ(u[0].reason, "too few keypoints (3 < 15)");
  EXPECT_EQ(u[1].index, 12);
  std::ofstream(p) << "# unposed frame x7: oops\n";
  EXPECT_THROW(ReadUnposedFrames(p.string()), FileError);
  fs::remove(p);
}

TEST(GuessUnposed, BetweenItsNeighboursInTheSequence) {
  Capture capture;
  capture.info.camera = CameraModel::Nominal(320, 240, 0.16, 260);
  for (int k = 0; k < 5; ++k) {
    FrameRecord f;
    f.index = 10 + k;
    f.file = "frames/f" + std::to_string(k) + ".png";
    capture.frames.push_back(f);
  }
  std::vector<FramePose> poses;
  for (int k : {0, 3}) {
    FramePose p;
    p.index = 10 + k;
    p.map_from_frame = Rigid2(0.1, 300.0 * k, 20.0 * k);
    poses.push_back(p);
  }
  FramePose other;  // frame 14 lies in another map
  other.index = 14;
  other.component = 1;
  poses.push_back(other);
  const std::vector<MosaicFrame> g = GuessUnposed(capture, poses, {11, 12, 14}, 0);
  ASSERT_EQ(g.size(), 3u);
  const Eigen::Vector2d c(capture.info.camera.cx, capture.info.camera.cy);
  const Eigen::Vector2d c0 = poses[0].map_from_frame * c, c3 = poses[1].map_from_frame * c;
  EXPECT_LT((g[0].map_from_frame * c - (c0 + (c3 - c0) / 3.0)).norm(), 1e-9);
  EXPECT_LT((g[1].map_from_frame * c - (c0 + 2.0 * (c3 - c0) / 3.0)).norm(), 1e-9);
  EXPECT_NEAR(g[1].map_from_frame.theta, 0.1, 1e-12);
  // After the last frame of map 0: at that frame.
  EXPECT_LT((g[2].map_from_frame * c - c3).norm(), 1e-9);
}

}  // namespace
}  // namespace mgps
