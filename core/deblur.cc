#include "core/deblur.h"

#include <algorithm>
#include <cmath>

#include <opencv2/imgproc.hpp>

namespace mgps {

cv::Mat LineBlurKernel(const Eigen::Vector2d& direction, double length_px) {
  const int half = static_cast<int>(std::ceil(0.5 * length_px)) + 1;
  cv::Mat k = cv::Mat::zeros(2 * half + 1, 2 * half + 1, CV_32F);
  const int samples = std::max(2, static_cast<int>(std::ceil(length_px * 4)));
  for (int i = 0; i < samples; ++i) {
    const double s = (static_cast<double>(i) / (samples - 1) - 0.5) * length_px;
    const double x = half + s * direction.x(), y = half + s * direction.y();
    const int x0 = static_cast<int>(std::floor(x)), y0 = static_cast<int>(std::floor(y));
    const double fx = x - x0, fy = y - y0;
    k.at<float>(y0, x0) += static_cast<float>((1 - fx) * (1 - fy));
    k.at<float>(y0, x0 + 1) += static_cast<float>(fx * (1 - fy));
    k.at<float>(y0 + 1, x0) += static_cast<float>((1 - fx) * fy);
    k.at<float>(y0 + 1, x0 + 1) += static_cast<float>(fx * fy);
  }
  return k / cv::sum(k)[0];
}

cv::Mat RemoveLineBlur(const cv::Mat& gray, const Eigen::Vector2d& direction, double length_px, double wiener_nsr) {
  CV_Assert(length_px > 0);
  return RemoveBlur(gray, LineBlurKernel(direction, length_px), wiener_nsr);
}

cv::Mat DefocusKernel(const cv::Mat& kernel, double sigma_px) {
  CV_Assert(kernel.type() == CV_32F && kernel.rows == kernel.cols && kernel.cols % 2 == 1 && sigma_px > 0);
  const int r = static_cast<int>(std::ceil(3 * sigma_px));
  cv::Mat padded, out;
  cv::copyMakeBorder(kernel, padded, r, r, r, r, cv::BORDER_CONSTANT, 0);
  cv::GaussianBlur(padded, out, cv::Size(2 * r + 1, 2 * r + 1), sigma_px, sigma_px, cv::BORDER_CONSTANT);
  return out / cv::sum(out)[0];
}

cv::Mat RemoveBlur(const cv::Mat& gray, const cv::Mat& kernel, double wiener_nsr) {
  CV_Assert(gray.channels() == 1 && !gray.empty() && wiener_nsr > 0 && kernel.type() == CV_32F &&
            kernel.rows == kernel.cols && kernel.cols % 2 == 1);
  const int pad = kernel.cols + 8;
  cv::Mat image;
  gray.convertTo(image, CV_32F);
  cv::Mat padded;
  cv::copyMakeBorder(image, padded, pad, pad, pad, pad, cv::BORDER_REFLECT);
  const int w = cv::getOptimalDFTSize(padded.cols), h = cv::getOptimalDFTSize(padded.rows);
  cv::copyMakeBorder(padded, padded, 0, h - padded.rows, 0, w - padded.cols, cv::BORDER_REFLECT);
  // The kernel with its centre at (0, 0), wrapped around.
  cv::Mat psf = cv::Mat::zeros(h, w, CV_32F);
  const int c = kernel.cols / 2;
  for (int y = 0; y < kernel.rows; ++y)
    for (int x = 0; x < kernel.cols; ++x) psf.at<float>((y - c + h) % h, (x - c + w) % w) += kernel.at<float>(y, x);
  cv::Mat G, H;
  cv::dft(padded, G, cv::DFT_COMPLEX_OUTPUT);
  cv::dft(psf, H, cv::DFT_COMPLEX_OUTPUT);
  // F = G conj(H) / (|H|^2 + nsr)
  cv::Mat numerator;
  cv::mulSpectrums(G, H, numerator, 0, /*conjB=*/true);
  cv::Mat hp[2], np[2];
  cv::split(H, hp);
  const cv::Mat denominator = hp[0].mul(hp[0]) + hp[1].mul(hp[1]) + wiener_nsr;
  cv::split(numerator, np);
  cv::divide(np[0], denominator, np[0]);
  cv::divide(np[1], denominator, np[1]);
  cv::merge(np, 2, numerator);
  cv::Mat restored;
  cv::dft(numerator, restored, cv::DFT_INVERSE | cv::DFT_REAL_OUTPUT | cv::DFT_SCALE);
  cv::Mat out;
  restored(cv::Rect(pad, pad, gray.cols, gray.rows)).convertTo(out, gray.type());
  return out;
}

double WeakestGradientDirection(const cv::Mat& gray) {
  cv::Mat f, gx, gy;
  gray.convertTo(f, CV_32F);
  cv::Sobel(f, gx, CV_32F, 1, 0, 3);
  cv::Sobel(f, gy, CV_32F, 0, 1, 3);
  const double sxx = gx.dot(gx), syy = gy.dot(gy), sxy = gx.dot(gy);
  // The largest-eigenvalue direction of [[sxx, sxy], [sxy, syy]] is 0.5 atan2(2 sxy, sxx - syy);
  // the weakest is perpendicular to it.
  double a = 0.5 * std::atan2(2 * sxy, sxx - syy) + 0.5 * M_PI;
  a = std::fmod(a, M_PI);
  return a < 0 ? a + M_PI : a;
}

}  // namespace mgps
