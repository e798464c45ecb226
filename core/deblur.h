// Linear motion blur: the line kernel of a camera that moves during its exposure, and its
// removal by Wiener deconvolution. A camera that moves L px during the exposure averages the
// ground along a segment of length L; deconvolving a frame for a segment of about the right
// direction and length restores the fine texture SIFT needs (docs/database.md, "Blurred
// frames").
#pragma once

#include <Eigen/Core>
#include <opencv2/core.hpp>

namespace mgps {

// The kernel of a blur of `length_px` along `direction` (unit; sign irrelevant), normalised to
// sum 1, with its centre at the middle pixel of an odd-sized square (bilinear splats of points
// spaced a quarter pixel along the segment).
cv::Mat LineBlurKernel(const Eigen::Vector2d& direction, double length_px);

// The image (one channel, 8U, 16U or 32F) deconvolved for LineBlurKernel(direction, length_px)
// by a Wiener filter of noise-to-signal power ratio `wiener_nsr` (larger: smoother, less
// ringing), with reflective padding against border ringing; of the input's type and size.
cv::Mat RemoveLineBlur(const cv::Mat& gray, const Eigen::Vector2d& direction, double length_px, double wiener_nsr);

// `kernel` further blurred by a defocus (Gaussian of sigma_px), sum 1, grown to hold it.
cv::Mat DefocusKernel(const cv::Mat& kernel, double sigma_px);

// The same for any blur kernel (CV_32F, odd square, centre at the middle pixel, sum 1).
cv::Mat RemoveBlur(const cv::Mat& gray, const cv::Mat& kernel, double wiener_nsr);

// The direction (radians in [0, pi), image x right, y down) along which the image's gradients
// are weakest: the least-eigenvalue direction of its structure tensor, where a motion blur
// points on an isotropic ground.
double WeakestGradientDirection(const cv::Mat& gray);

}  // namespace mgps
