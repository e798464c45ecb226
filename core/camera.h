// Pinhole camera with Brown-Conrady distortion (OpenCV's k1 k2 p1 p2 k3), looking straight down.
//
// "Ideal" pixels are undistorted pixels on the same grid (same fx, fy, cx, cy). At the nominal
// camera height one ideal pixel covers mm_per_px millimetres of ground, so map coordinates in
// pixels are ideal frame pixels moved rigidly.
#pragma once

#include <string>
#include <vector>

#include <Eigen/Core>

namespace mgps {

struct CameraModel {
  // Image size in pixels.
  int width = 1280;
  int height = 1024;
  // Focal lengths and principal point in pixels (pixel centres at integer coordinates).
  double fx = 1625.0;
  double fy = 1625.0;
  double cx = 639.5;
  double cy = 511.5;
  // Radial (k1, k2, k3) and tangential (p1, p2) distortion, OpenCV convention.
  double k1 = 0.0;
  double k2 = 0.0;
  double p1 = 0.0;
  double p2 = 0.0;
  double k3 = 0.0;
  // Ground millimetres per ideal pixel at the nominal height.
  double mm_per_px = 0.16;
  // Nominal camera height above the ground, mm (fx = height_mm / mm_per_px for a pinhole).
  double height_mm = 260.0;

  // A camera of the given size whose centre and focal length follow from mm_per_px and height.
  static CameraModel Nominal(int width, int height, double mm_per_px, double height_mm);

  bool HasDistortion() const;
  // Ideal pixel -> distorted (observed) pixel.
  Eigen::Vector2d Distort(const Eigen::Vector2d& ideal_px) const;
  // Distorted (observed) pixel -> ideal pixel, by fixed-point iteration (as cv::undistortPoints).
  Eigen::Vector2d Undistort(const Eigen::Vector2d& distorted_px) const;
  // Undistorts keypoint positions in place: xs[i], ys[i].
  void UndistortPoints(std::vector<float>* xs, std::vector<float>* ys) const;

  // Logs the first bad field to stderr and returns false.
  bool Check() const;
};

}  // namespace mgps
