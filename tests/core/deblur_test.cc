// Motion blur removal: the Wiener deconvolution undoes a line blur of a known direction, and
// the weakest-gradient direction finds the blur's direction on an isotropic texture.
#include <cmath>
#include <random>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "core/deblur.h"

namespace mgps {
namespace {

// Isotropic speckle: white noise smoothed by a small Gaussian, 8-bit.
cv::Mat Speckle(int w, int h, uint64_t seed) {
  cv::Mat f(h, w, CV_32F);
  std::mt19937_64 rng(seed);
  std::normal_distribution<float> n(0.0f, 1.0f);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) f.at<float>(y, x) = n(rng);
  cv::GaussianBlur(f, f, cv::Size(0, 0), 1.2);
  cv::normalize(f, f, 30, 225, cv::NORM_MINMAX);
  cv::Mat u;
  f.convertTo(u, CV_8U);
  return u;
}

double RmsDifference(const cv::Mat& a, const cv::Mat& b) {
  const cv::Rect inner(16, 16, a.cols - 32, a.rows - 32);  // away from the borders
  cv::Mat fa, fb;
  a(inner).convertTo(fa, CV_32F);
  b(inner).convertTo(fb, CV_32F);
  return cv::norm(fa, fb, cv::NORM_L2) / std::sqrt(static_cast<double>(inner.area()));
}

TEST(Deblur, LineKernelSumsToOneAlongItsDirection) {
  const cv::Mat k = LineBlurKernel(Eigen::Vector2d(1, 0), 7);
  EXPECT_NEAR(cv::sum(k)[0], 1.0, 1e-5);
  EXPECT_EQ(k.cols % 2, 1);
  // Horizontal: only the middle row (and the bilinear neighbour below) carry weight.
  const int c = k.rows / 2;
  EXPECT_GT(cv::sum(k.row(c))[0], 0.99);
  EXPECT_EQ(cv::sum(k.row(0))[0], 0.0);
}

TEST(Deblur, DeconvolutionUndoesALineBlur) {
  const cv::Mat sharp = Speckle(256, 192, 3);
  for (const double angle_deg : {0.0, 30.0, 90.0, 135.0}) {
    const double a = angle_deg * M_PI / 180.0;
    const Eigen::Vector2d d(std::cos(a), std::sin(a));
    cv::Mat blurred;
    cv::filter2D(sharp, blurred, -1, LineBlurKernel(d, 9), cv::Point(-1, -1), 0, cv::BORDER_REFLECT);
    const cv::Mat restored = RemoveLineBlur(blurred, d, 9, 0.01);
    ASSERT_EQ(restored.type(), sharp.type());
    ASSERT_EQ(restored.size(), sharp.size());
    const double before = RmsDifference(blurred, sharp), after = RmsDifference(restored, sharp);
    EXPECT_LT(after, 0.5 * before) << angle_deg << " deg: " << before << " -> " << after;
    // The wrong direction does not restore it.
    const Eigen::Vector2d wrong(-d.y(), d.x());
    EXPECT_GT(RmsDifference(RemoveLineBlur(blurred, wrong, 9, 0.01), sharp), after) << angle_deg;
  }
}

TEST(Deblur, AMotionBlurWithADefocusIsUndoneByTheirJointKernel) {
  const cv::Mat sharp = Speckle(256, 192, 5);
  const Eigen::Vector2d d(std::cos(0.4), std::sin(0.4));
  const cv::Mat line = LineBlurKernel(d, 8);
  const cv::Mat both = DefocusKernel(line, 1.5);
  EXPECT_NEAR(cv::sum(both)[0], 1.0, 1e-5);
  EXPECT_EQ(both.cols % 2, 1);
  EXPECT_GT(both.cols, line.cols);
  cv::Mat blurred;
  cv::filter2D(sharp, blurred, -1, both, cv::Point(-1, -1), 0, cv::BORDER_REFLECT);
  const double before = RmsDifference(blurred, sharp);
  const double joint = RmsDifference(RemoveBlur(blurred, both, 0.01), sharp);
  const double motion_only = RmsDifference(RemoveLineBlur(blurred, d, 8, 0.01), sharp);
  EXPECT_LT(joint, 0.8 * before) << before << " -> " << joint;
  EXPECT_LT(joint, motion_only) << "the defocus left in";
  // RemoveLineBlur is RemoveBlur of the line kernel.
  EXPECT_EQ(cv::norm(RemoveLineBlur(blurred, d, 8, 0.05), RemoveBlur(blurred, line, 0.05), cv::NORM_INF), 0.0);
}

TEST(Deblur, WeakestGradientsPointAlongTheBlur) {
  const cv::Mat sharp = Speckle(320, 240, 5);
  for (const double angle_deg : {10.0, 60.0, 100.0, 170.0}) {
    const double a = angle_deg * M_PI / 180.0;
    cv::Mat blurred;
    cv::filter2D(sharp, blurred, -1, LineBlurKernel(Eigen::Vector2d(std::cos(a), std::sin(a)), 8), cv::Point(-1, -1),
                 0, cv::BORDER_REFLECT);
    const double found = WeakestGradientDirection(blurred);
    EXPECT_GE(found, 0.0);
    EXPECT_LT(found, M_PI);
    const double off = std::abs(std::remainder(found - a, M_PI));
    EXPECT_LT(off, 10.0 * M_PI / 180.0) << angle_deg << " deg, found " << found * 180 / M_PI;
  }
}

}  // namespace
}  // namespace mgps
