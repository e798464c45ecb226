// MakePhotoTexture: a photograph of real ground used as the texture.
#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "simulation/texture.h"

namespace mgps {
namespace {

// Photo pixel (i, j) covers [i, i+1) x [j, j+1) photo-pixel units with its value at the centre
// (i + 0.5, j + 0.5), the same convention as RenderTexturePatch, so rendering a photo texture
// at its own scale reproduces the photo. Outside the centres the edge value is held.
class PhotoTexture : public GroundTexture {
 public:
  PhotoTexture(cv::Mat gray, double mm_per_photo_px)
      : image_(std::move(gray)), px_per_mm_(1.0 / mm_per_photo_px), mm_per_px_(mm_per_photo_px) {}

  float Albedo(double x_mm, double y_mm) const override {
    const double max_x = image_.cols - 1;
    const double max_y = image_.rows - 1;
    const double fx = std::clamp(x_mm * px_per_mm_ - 0.5, 0.0, max_x);
    const double fy = std::clamp(y_mm * px_per_mm_ - 0.5, 0.0, max_y);
    const int x0 = std::min(static_cast<int>(fx), image_.cols - 1);
    const int y0 = std::min(static_cast<int>(fy), image_.rows - 1);
    const int x1 = std::min(x0 + 1, image_.cols - 1);
    const int y1 = std::min(y0 + 1, image_.rows - 1);
    const float tx = static_cast<float>(fx - x0);
    const float ty = static_cast<float>(fy - y0);
    const float* r0 = image_.ptr<float>(y0);
    const float* r1 = image_.ptr<float>(y1);
    const float top = r0[x0] + (r0[x1] - r0[x0]) * tx;
    const float bottom = r1[x0] + (r1[x1] - r1[x0]) * tx;
    return top + (bottom - top) * ty;
  }

  bool Bounds(double* width_mm, double* height_mm) const override {
    if (width_mm != nullptr) *width_mm = image_.cols * mm_per_px_;
    if (height_mm != nullptr) *height_mm = image_.rows * mm_per_px_;
    return true;
  }

 private:
  cv::Mat image_;  // CV_32FC1 in [0, 1]
  double px_per_mm_;
  double mm_per_px_;
};

}  // namespace

std::unique_ptr<GroundTexture> MakePhotoTexture(const std::string& path, double mm_per_photo_px) {
  if (!(mm_per_photo_px > 0.0) || !std::isfinite(mm_per_photo_px)) {
    throw std::invalid_argument("MakePhotoTexture: mm_per_photo_px must be positive, got " +
                                std::to_string(mm_per_photo_px));
  }
  const cv::Mat raw = cv::imread(path, cv::IMREAD_GRAYSCALE | cv::IMREAD_ANYDEPTH);
  if (raw.empty()) {
    throw std::runtime_error("MakePhotoTexture: cannot read image '" + path + "'");
  }
  double scale = 1.0;
  switch (raw.depth()) {
    case CV_8U:
      scale = 1.0 / 255.0;
      break;
    case CV_16U:
      scale = 1.0 / 65535.0;
      break;
    case CV_32F:
    case CV_64F:
      scale = 1.0;
      break;
    default:
      throw std::runtime_error("MakePhotoTexture: unsupported pixel depth in '" + path + "'");
  }
  cv::Mat gray;
  raw.convertTo(gray, CV_32F, scale);
  // Float images may hold anything; the albedo contract is [0, 1].
  cv::max(gray, 0.0, gray);
  cv::min(gray, 1.0, gray);
  return std::make_unique<PhotoTexture>(std::move(gray), mm_per_photo_px);
}

}  // namespace mgps
