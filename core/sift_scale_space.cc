#include "core/sift_scale_space.h"

#include <algorithm>
#include <cfloat>
#include <cmath>

#include <opencv2/imgproc.hpp>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

namespace mgps {
namespace {

constexpr float kInputSigma = 0.5f;     // blur assumed in the input image
constexpr int kBorder = 5;              // no keypoint this close to an octave's edge
constexpr int kMaxRefineSteps = 5;      // Newton steps of the sub-pixel refinement
constexpr int kOrientationBins = 36;
constexpr float kOrientationSigma = 1.5f;   // x keypoint sigma: the orientation window's blur
constexpr float kOrientationRadius = 4.5f;  // x keypoint sigma: its radius (3 x its blur)
constexpr float kOrientationPeak = 0.8f;    // a second orientation within this of the highest
constexpr int kDescriptorWidth = 4;         // 4 x 4 cells ...
constexpr int kDescriptorBins = 8;          // ... of 8 orientations
constexpr float kDescriptorCell = 3.0f;     // cell side, x keypoint sigma
constexpr float kDescriptorClamp = 0.2f;    // components clamped at this after normalisation
constexpr float kDescriptorQuantum = 512.0f;

// atan2 in degrees in [0, 360), Abramowitz and Stegun 4.4.49 on [0, 1] (error 1e-5 rad), plain
// float arithmetic so that it gives the same bits on every run.
inline float Atan2Deg(float y, float x) {
  const float ax = std::abs(x), ay = std::abs(y);
  const bool steep = ay > ax;
  const float t = steep ? ax / ay : (ax > 0 ? ay / ax : 0.0f);
  const float t2 = t * t;
  float a = t * (0.9998660f + t2 * (-0.3302995f + t2 * (0.1801410f + t2 * (-0.0851330f + t2 * 0.0208351f))));
  a *= 57.29577951f;
  if (steep) a = 90.0f - a;
  if (x < 0) a = 180.0f - a;
  if (y < 0) a = 360.0f - a;
  return a >= 360.0f ? a - 360.0f : a;
}

// Gradient magnitude and Atan2Deg angle of the pixels x = x0 + k * step, k < count, of a row
// (dx = row[x + 1] - row[x - 1], dy = up[x] - down[x]): four at a time without branches, the
// same float operations as the scalar Atan2Deg and sqrt, so the same bits. The rows must lie in
// a continuous image with a row below `row` (the loads of step 2 reach one float past x + 1).
void Gradients(const float* row, const float* up, const float* down, int x0, int step, int count, float* mag,
               float* deg) {
  int k = 0;
#if defined(__SSE2__)
  auto every = [step](const float* p) {
    if (step == 1) return _mm_loadu_ps(p);
    return _mm_shuffle_ps(_mm_loadu_ps(p), _mm_loadu_ps(p + 4), _MM_SHUFFLE(2, 0, 2, 0));
  };
  if (step == 1 || step == 2) {
    const __m128 sign = _mm_set1_ps(-0.0f), zero = _mm_setzero_ps();
    for (; k + 4 <= count; k += 4) {
      const int x = x0 + k * step;
      const __m128 dx = _mm_sub_ps(every(row + x + 1), every(row + x - 1));
      const __m128 dy = _mm_sub_ps(every(up + x), every(down + x));
      _mm_storeu_ps(mag + k, _mm_sqrt_ps(_mm_add_ps(_mm_mul_ps(dx, dx), _mm_mul_ps(dy, dy))));
      const __m128 ax = _mm_andnot_ps(sign, dx), ay = _mm_andnot_ps(sign, dy);
      const __m128 steep = _mm_cmpgt_ps(ay, ax);
      const __m128 den = _mm_max_ps(ax, ay);
      const __m128 t = _mm_and_ps(_mm_div_ps(_mm_min_ps(ax, ay), den), _mm_cmpgt_ps(den, zero));
      const __m128 t2 = _mm_mul_ps(t, t);
      __m128 p = _mm_add_ps(_mm_set1_ps(-0.0851330f), _mm_mul_ps(t2, _mm_set1_ps(0.0208351f)));
      p = _mm_add_ps(_mm_set1_ps(0.1801410f), _mm_mul_ps(t2, p));
      p = _mm_add_ps(_mm_set1_ps(-0.3302995f), _mm_mul_ps(t2, p));
      p = _mm_add_ps(_mm_set1_ps(0.9998660f), _mm_mul_ps(t2, p));
      __m128 a = _mm_mul_ps(_mm_mul_ps(t, p), _mm_set1_ps(57.29577951f));
      auto pick = [](__m128 mask, __m128 yes, __m128 no) {
        return _mm_or_ps(_mm_and_ps(mask, yes), _mm_andnot_ps(mask, no));
      };
      a = pick(steep, _mm_sub_ps(_mm_set1_ps(90.0f), a), a);
      a = pick(_mm_cmplt_ps(dx, zero), _mm_sub_ps(_mm_set1_ps(180.0f), a), a);
      a = pick(_mm_cmplt_ps(dy, zero), _mm_sub_ps(_mm_set1_ps(360.0f), a), a);
      const __m128 full = _mm_set1_ps(360.0f);
      _mm_storeu_ps(deg + k, pick(_mm_cmpge_ps(a, full), _mm_sub_ps(a, full), a));
    }
  }
#endif
  for (; k < count; ++k) {
    const int x = x0 + k * step;
    const float dx = row[x + 1] - row[x - 1], dy = up[x] - down[x];
    mag[k] = std::sqrt(dx * dx + dy * dy);
    deg[k] = Atan2Deg(dy, dx);
  }
}

#if defined(__SSE2__)
// Whether any of the 4 pixels at v can be an extremum of |DoG| > threshold: a necessary test
// (beyond the threshold and at least, or at most, its left, right, upper and lower neighbour).
inline bool MayBeExtremum4(const float* v, const float* up, const float* down, float threshold) {
  const __m128 x = _mm_loadu_ps(v), l = _mm_loadu_ps(v - 1), r = _mm_loadu_ps(v + 1);
  const __m128 u = _mm_loadu_ps(up), d = _mm_loadu_ps(down);
  const __m128 hi = _mm_and_ps(_mm_and_ps(_mm_cmpgt_ps(x, _mm_set1_ps(threshold)), _mm_cmpge_ps(x, l)),
                               _mm_and_ps(_mm_and_ps(_mm_cmpge_ps(x, r), _mm_cmpge_ps(x, u)), _mm_cmpge_ps(x, d)));
  const __m128 lo = _mm_and_ps(_mm_and_ps(_mm_cmplt_ps(x, _mm_set1_ps(-threshold)), _mm_cmple_ps(x, l)),
                               _mm_and_ps(_mm_and_ps(_mm_cmple_ps(x, r), _mm_cmple_ps(x, u)), _mm_cmple_ps(x, d)));
  return _mm_movemask_ps(_mm_or_ps(hi, lo)) != 0;
}
#endif

// Gaussian kernels cut at 3 sigma (OpenCV's default for float images is 4 sigma): 0.3 % of the
// weight, a quarter fewer taps in the blurs that are most of the pyramid's time.
cv::Size KernelSize(double sigma) {
  const int k = 2 * static_cast<int>(std::ceil(3 * sigma)) + 1;
  return cv::Size(k, k);
}

// dst(y, x) = src(2y, 2x): the next octave's first layer (its blur is twice sigma already).
cv::Mat HalfSize(const cv::Mat& src) {
  cv::Mat dst(src.rows / 2, src.cols / 2, CV_32F);
  for (int y = 0; y < dst.rows; ++y) {
    const float* s = src.ptr<float>(2 * y);
    float* d = dst.ptr<float>(y);
    for (int x = 0; x < dst.cols; ++x) d[x] = s[2 * x];
  }
  return dst;
}

// Solves the 3 x 3 system h x = b by Gaussian elimination with partial pivoting; false when
// singular (inline: a Newton step of every candidate keypoint solves one).
bool Solve3(const float h[3][3], const float b[3], float x[3]) {
  double a[3][4];
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) a[r][c] = h[r][c];
    a[r][3] = b[r];
  }
  for (int c = 0; c < 3; ++c) {
    int p = c;
    for (int r = c + 1; r < 3; ++r)
      if (std::abs(a[r][c]) > std::abs(a[p][c])) p = r;
    if (!(std::abs(a[p][c]) > 1e-30)) return false;
    if (p != c)
      for (int k = 0; k < 4; ++k) std::swap(a[c][k], a[p][k]);
    for (int r = c + 1; r < 3; ++r) {
      const double f = a[r][c] / a[c][c];
      for (int k = c; k < 4; ++k) a[r][k] -= f * a[c][k];
    }
  }
  for (int r = 2; r >= 0; --r) {
    double v = a[r][3];
    for (int k = r + 1; k < 3; ++k) v -= a[r][k] * x[k];
    x[r] = static_cast<float>(v / a[r][r]);
  }
  return true;
}

}  // namespace

SiftScaleSpace::SiftScaleSpace(const cv::Mat& image, int octave_layers, double sigma, int octaves)
    : layers_(octave_layers), sigma_(sigma) {
  CV_Assert(image.type() == CV_8UC1 && image.cols >= 16 && image.rows >= 16);
  CV_Assert(octave_layers >= 1 && sigma > 0 && octaves >= 0);
  const int fit = std::max(1, cvRound(std::log2(static_cast<double>(std::min(image.cols, image.rows)))) - 2);
  octaves_ = octaves > 0 ? std::min(octaves, fit) : fit;
  cv::Mat f, base;
  image.convertTo(f, CV_32F);
  const double first = std::sqrt(std::max(sigma * sigma - kInputSigma * kInputSigma, 0.01));
  cv::GaussianBlur(f, base, KernelSize(first), first, first);
  // The blur added between layers i - 1 and i: total sigma k^i sigma with k = 2^(1 / layers).
  const int per = layers_ + 3;
  std::vector<double> step(per);
  const double k = std::pow(2.0, 1.0 / layers_);
  step[0] = sigma;
  for (int i = 1; i < per; ++i) {
    const double prev = std::pow(k, i - 1) * sigma, total = prev * k;
    step[i] = std::sqrt(total * total - prev * prev);
  }
  gauss_.resize(static_cast<size_t>(octaves_) * per);
  dog_.resize(static_cast<size_t>(octaves_) * (layers_ + 2));
  for (int o = 0; o < octaves_; ++o) {
    for (int i = 0; i < per; ++i) {
      cv::Mat& g = gauss_[o * per + i];
      if (i == 0) {
        g = o == 0 ? base : HalfSize(gauss_[(o - 1) * per + layers_]);
      } else {
        cv::GaussianBlur(gauss_[o * per + i - 1], g, KernelSize(step[i]), step[i], step[i]);
      }
    }
    for (int i = 0; i < layers_ + 2; ++i)
      cv::subtract(gauss_[o * per + i + 1], gauss_[o * per + i], dog_[o * (layers_ + 2) + i]);
  }
}

std::vector<cv::KeyPoint> SiftScaleSpace::Detect(double contrast_threshold, double edge_threshold) const {
  std::vector<cv::KeyPoint> out;
  // A candidate's |DoG| (intensities 0..255) must pass half the final contrast test first.
  const float threshold = std::floor(0.5 * contrast_threshold / layers_ * 255);
  const float img_scale = 1.0f / 255, deriv = 0.5f * img_scale, second = img_scale, cross = 0.25f * img_scale;
  const float edge = static_cast<float>(edge_threshold);
  for (int o = 0; o < octaves_; ++o) {
    const int rows = Dog(o, 0).rows, cols = Dog(o, 0).cols;
    if (rows <= 2 * kBorder || cols <= 2 * kBorder) continue;
    for (int l = 1; l <= layers_; ++l) {
      const cv::Mat &cur = Dog(o, l), &below = Dog(o, l - 1), &above = Dog(o, l + 1);
      for (int r = kBorder; r < rows - kBorder; ++r) {
        const float *c0 = cur.ptr<float>(r), *cm = cur.ptr<float>(r - 1), *cp = cur.ptr<float>(r + 1);
        const float *b0 = below.ptr<float>(r), *bm = below.ptr<float>(r - 1), *bp = below.ptr<float>(r + 1);
        const float *a0 = above.ptr<float>(r), *am = above.ptr<float>(r - 1), *ap = above.ptr<float>(r + 1);
        for (int c = kBorder; c < cols - kBorder; ++c) {
#if defined(__SSE2__)
          // Four pixels at a time: skip them when none can be an extremum (none beyond the
          // threshold and above, or below, its four neighbours in the layer).
          if (((c - kBorder) & 3) == 0 && c + 4 <= cols - kBorder && !MayBeExtremum4(c0 + c, cm + c, cp + c, threshold)) {
            c += 3;
            continue;
          }
#endif
          const float v = c0[c];
          // An extremum among its 26 neighbours in space and scale (ties allowed, as OpenCV).
          bool extremum;
          if (v > threshold) {
            extremum = v >= c0[c - 1] && v >= c0[c + 1] && v >= cm[c - 1] && v >= cm[c] && v >= cm[c + 1] &&
                       v >= cp[c - 1] && v >= cp[c] && v >= cp[c + 1] && v >= b0[c - 1] && v >= b0[c] &&
                       v >= b0[c + 1] && v >= bm[c - 1] && v >= bm[c] && v >= bm[c + 1] && v >= bp[c - 1] &&
                       v >= bp[c] && v >= bp[c + 1] && v >= a0[c - 1] && v >= a0[c] && v >= a0[c + 1] &&
                       v >= am[c - 1] && v >= am[c] && v >= am[c + 1] && v >= ap[c - 1] && v >= ap[c] &&
                       v >= ap[c + 1];
          } else if (v < -threshold) {
            extremum = v <= c0[c - 1] && v <= c0[c + 1] && v <= cm[c - 1] && v <= cm[c] && v <= cm[c + 1] &&
                       v <= cp[c - 1] && v <= cp[c] && v <= cp[c + 1] && v <= b0[c - 1] && v <= b0[c] &&
                       v <= b0[c + 1] && v <= bm[c - 1] && v <= bm[c] && v <= bm[c + 1] && v <= bp[c - 1] &&
                       v <= bp[c] && v <= bp[c + 1] && v <= a0[c - 1] && v <= a0[c] && v <= a0[c + 1] &&
                       v <= am[c - 1] && v <= am[c] && v <= am[c + 1] && v <= ap[c - 1] && v <= ap[c] &&
                       v <= ap[c + 1];
          } else {
            continue;
          }
          if (!extremum) continue;
          // Sub-pixel, sub-layer refinement: Newton steps on the DoG's quadratic fit.
          int rr = r, cc = c, ll = l;
          float xr = 0, xc = 0, xl = 0;
          bool ok = false;
          for (int step = 0; step < kMaxRefineSteps; ++step) {
            const cv::Mat &d = Dog(o, ll), &p = Dog(o, ll - 1), &n = Dog(o, ll + 1);
            auto at = [&](const cv::Mat& m, int y, int x) { return m.at<float>(y, x); };
            const float g[3] = {(at(d, rr, cc + 1) - at(d, rr, cc - 1)) * deriv,
                                (at(d, rr + 1, cc) - at(d, rr - 1, cc)) * deriv,
                                (at(n, rr, cc) - at(p, rr, cc)) * deriv};
            const float v2 = at(d, rr, cc) * 2;
            const float dxx = (at(d, rr, cc + 1) + at(d, rr, cc - 1) - v2) * second;
            const float dyy = (at(d, rr + 1, cc) + at(d, rr - 1, cc) - v2) * second;
            const float dss = (at(n, rr, cc) + at(p, rr, cc) - v2) * second;
            const float dxy = (at(d, rr + 1, cc + 1) - at(d, rr + 1, cc - 1) - at(d, rr - 1, cc + 1) +
                               at(d, rr - 1, cc - 1)) * cross;
            const float dxs = (at(n, rr, cc + 1) - at(n, rr, cc - 1) - at(p, rr, cc + 1) + at(p, rr, cc - 1)) * cross;
            const float dys = (at(n, rr + 1, cc) - at(n, rr - 1, cc) - at(p, rr + 1, cc) + at(p, rr - 1, cc)) * cross;
            const float h[3][3] = {{dxx, dxy, dxs}, {dxy, dyy, dys}, {dxs, dys, dss}};
            float x[3];
            if (!Solve3(h, g, x)) break;
            xc = -x[0], xr = -x[1], xl = -x[2];
            if (std::abs(xc) < 0.5f && std::abs(xr) < 0.5f && std::abs(xl) < 0.5f) {
              ok = true;
              break;
            }
            if (!(std::abs(xc) < 1e6f && std::abs(xr) < 1e6f && std::abs(xl) < 1e6f)) break;
            cc += cvRound(xc), rr += cvRound(xr), ll += cvRound(xl);
            if (ll < 1 || ll > layers_ || cc < kBorder || cc >= cols - kBorder || rr < kBorder || rr >= rows - kBorder)
              break;
          }
          if (!ok) continue;
          const cv::Mat &d = Dog(o, ll), &p = Dog(o, ll - 1), &n = Dog(o, ll + 1);
          auto at = [&](const cv::Mat& m, int y, int x) { return m.at<float>(y, x); };
          const float gx = (at(d, rr, cc + 1) - at(d, rr, cc - 1)) * deriv;
          const float gy = (at(d, rr + 1, cc) - at(d, rr - 1, cc)) * deriv;
          const float gs = (at(n, rr, cc) - at(p, rr, cc)) * deriv;
          const float contrast = at(d, rr, cc) * img_scale + 0.5f * (gx * xc + gy * xr + gs * xl);
          if (std::abs(contrast) * layers_ < contrast_threshold) continue;
          // Edge test (Lowe 4.1): the ratio of the principal curvatures below edge_threshold.
          const float v2 = at(d, rr, cc) * 2;
          const float dxx = (at(d, rr, cc + 1) + at(d, rr, cc - 1) - v2) * second;
          const float dyy = (at(d, rr + 1, cc) + at(d, rr - 1, cc) - v2) * second;
          const float dxy = (at(d, rr + 1, cc + 1) - at(d, rr + 1, cc - 1) - at(d, rr - 1, cc + 1) +
                             at(d, rr - 1, cc - 1)) * cross;
          const float tr = dxx + dyy, det = dxx * dyy - dxy * dxy;
          if (det <= 0 || tr * tr * edge >= (edge + 1) * (edge + 1) * det) continue;
          cv::KeyPoint kp;
          const float unit = static_cast<float>(1 << o);
          kp.pt = cv::Point2f((cc + xc) * unit, (rr + xr) * unit);
          kp.size = static_cast<float>(sigma_ * std::pow(2.0, (ll + xl) / layers_) * unit * 2);
          kp.response = std::abs(contrast);
          kp.angle = -1;
          kp.octave = o + 256 * ll;
          out.push_back(kp);
        }
      }
    }
  }
  // Two starting pixels can refine to the same keypoint: keep one (by position, then size).
  auto before = [](const cv::KeyPoint& a, const cv::KeyPoint& b) {
    if (a.pt.y != b.pt.y) return a.pt.y < b.pt.y;
    if (a.pt.x != b.pt.x) return a.pt.x < b.pt.x;
    if (a.size != b.size) return a.size < b.size;
    return a.response > b.response;
  };
  std::sort(out.begin(), out.end(), before);
  out.erase(std::unique(out.begin(), out.end(),
                        [](const cv::KeyPoint& a, const cv::KeyPoint& b) { return a.pt == b.pt && a.size == b.size; }),
            out.end());
  return out;
}

SiftScaleSpace::OctavePoint SiftScaleSpace::AtOctave(const cv::KeyPoint& kp) const {
  const int o = kp.octave & 255, l = kp.octave >> 8;
  const cv::Mat& img = Gaussian(o, l);
  CV_Assert(img.isContinuous());  // Gradients' loads
  const float unit = 1.0f / (1 << o);
  return {img, kp.size * 0.5f * unit, cvRound(kp.pt.x * unit), cvRound(kp.pt.y * unit)};
}

std::vector<cv::KeyPoint> SiftScaleSpace::Orient(const std::vector<cv::KeyPoint>& keypoints) const {
  std::vector<cv::KeyPoint> out;
  out.reserve(keypoints.size() + keypoints.size() / 4);
  const int n = kOrientationBins;
  std::vector<float> weight, mag, deg;
  for (const cv::KeyPoint& kp : keypoints) {
    const OctavePoint at = AtOctave(kp);
    const cv::Mat& img = at.img;
    const float scl = at.scl;
    const int px = at.px, py = at.py;
    const int radius = cvRound(kOrientationRadius * scl);
    const float blur = kOrientationSigma * scl;
    // exp(-(i^2 + j^2) / (2 blur^2)) = w(i) w(j).
    weight.resize(2 * radius + 1);
    for (int i = -radius; i <= radius; ++i) weight[i + radius] = std::exp(-(i * i) / (2.0f * blur * blur));
    float raw[kOrientationBins] = {0};
    // The columns inside the image (0 < x < cols - 1), j in [j0, j1].
    const int j0 = std::max(-radius, 1 - px), j1 = std::min(radius, img.cols - 2 - px);
    if (j1 >= j0) {
      mag.resize(j1 - j0 + 1);
      deg.resize(j1 - j0 + 1);
    }
    for (int i = -radius; i <= radius && j1 >= j0; ++i) {
      const int y = py + i;
      if (y <= 0 || y >= img.rows - 1) continue;
      Gradients(img.ptr<float>(y), img.ptr<float>(y - 1), img.ptr<float>(y + 1), px + j0, 1, j1 - j0 + 1, mag.data(),
                deg.data());
      const float wi = weight[i + radius];
      for (int j = j0; j <= j1; ++j) {
        int bin = cvRound(deg[j - j0] * (n / 360.0f));
        if (bin >= n) bin -= n;
        raw[bin] += wi * weight[j + radius] * mag[j - j0];
      }
    }
    float hist[kOrientationBins];
    for (int i = 0; i < n; ++i)
      hist[i] = (raw[(i + n - 2) % n] + raw[(i + 2) % n]) * (1.0f / 16) +
                (raw[(i + n - 1) % n] + raw[(i + 1) % n]) * (4.0f / 16) + raw[i] * (6.0f / 16);
    const float highest = *std::max_element(hist, hist + n);
    for (int j = 0; j < n; ++j) {
      const int left = j > 0 ? j - 1 : n - 1, right = j < n - 1 ? j + 1 : 0;
      if (!(hist[j] > hist[left] && hist[j] > hist[right] && hist[j] >= kOrientationPeak * highest)) continue;
      float bin = j + 0.5f * (hist[left] - hist[right]) / (hist[left] - 2 * hist[j] + hist[right]);
      bin = bin < 0 ? n + bin : (bin >= n ? bin - n : bin);
      cv::KeyPoint oriented = kp;
      // OpenCV's convention: 360 minus the gradient angle (y up), which turns with x right, y down.
      oriented.angle = 360.0f - (360.0f / n) * bin;
      if (std::abs(oriented.angle - 360.0f) < FLT_EPSILON) oriented.angle = 0.0f;
      out.push_back(oriented);
    }
  }
  return out;
}

cv::Mat SiftScaleSpace::Describe(const std::vector<cv::KeyPoint>& keypoints, int step) const {
  CV_Assert(step >= 1);
  constexpr int d = kDescriptorWidth, n = kDescriptorBins;
  constexpr int len = d * d * n;
  cv::Mat out(static_cast<int>(keypoints.size()), len, CV_32F);
  // Histogram with a cell of margin on each side in space and one extra orientation bin each way.
  constexpr int hist_len = (d + 2) * (d + 2) * (n + 2);
  float hist[hist_len];
  std::vector<float> weight, grad_mag, grad_deg;
  for (size_t k = 0; k < keypoints.size(); ++k) {
    const cv::KeyPoint& kp = keypoints[k];
    const OctavePoint at = AtOctave(kp);
    const cv::Mat& img = at.img;
    const float scl = at.scl;
    const int px = at.px, py = at.py;
    float ori = 360.0f - kp.angle;
    if (std::abs(ori - 360.0f) < FLT_EPSILON) ori = 0.0f;
    const float cell = kDescriptorCell * scl;
    int radius = cvRound(cell * std::sqrt(2.0f) * (d + 1) * 0.5f);
    radius = std::min(radius, static_cast<int>(std::sqrt(double(img.cols) * img.cols + double(img.rows) * img.rows)));
    const float cos_t = std::cos(ori * static_cast<float>(CV_PI / 180)) / cell;
    const float sin_t = std::sin(ori * static_cast<float>(CV_PI / 180)) / cell;
    const float bins_per_deg = n / 360.0f;
    // The window's Gaussian, exp(-(i^2 + j^2) / (2 (d / 2)^2 cell^2)), is separable too.
    weight.resize(2 * radius + 1);
    for (int i = -radius; i <= radius; ++i)
      weight[i + radius] = std::exp(-(i * i) / (0.5f * d * d * cell * cell));
    std::fill(hist, hist + hist_len, 0.0f);
    // Samples on a grid of `step` px centred on the keypoint (every pixel at step 1).
    const int first = -(radius / step) * step;
    for (int i = first; i <= radius; i += step) {
      const int y = py + i;
      if (y <= 0 || y >= img.rows - 1) continue;
      const float* row = img.ptr<float>(y);
      const float* up = img.ptr<float>(y - 1);
      const float* down = img.ptr<float>(y + 1);
      const float wi = weight[i + radius];
      // Only the samples of this row that can fall in the rotated square of the d + 1 cells
      // the bins reach, |j cos - i sin| and |j sin + i cos| below (d + 1) / 2 cells (the test
      // below still decides; this skips the samples certainly outside, about half).
      int j0 = first, j1 = radius;
      {
        const float half = 0.5f * (d + 1) + 0.01f;
        double lo = -1e30, hi = 1e30;
        const float slope[2] = {cos_t, sin_t}, offset[2] = {-i * sin_t, i * cos_t};
        for (int t = 0; t < 2; ++t) {
          if (std::abs(slope[t]) > 1e-9f) {
            double u = (-half - offset[t]) / slope[t], v = (half - offset[t]) / slope[t];
            if (u > v) std::swap(u, v);
            lo = std::max(lo, u), hi = std::min(hi, v);
          } else if (std::abs(offset[t]) >= half) {
            lo = 1, hi = 0;
          }
        }
        if (!(lo <= hi)) continue;
        while (j0 < lo - 1) j0 += step;
        while (j1 > hi + 1) j1 -= step;
        j1 = std::max(j1, j0 - step);
      }
      // The samples inside the image (0 < x < cols - 1), j1 on the grid of j0.
      while (j0 <= j1 && px + j0 <= 0) j0 += step;
      if (j1 < j0) continue;
      j1 = j0 + (j1 - j0) / step * step;
      while (j1 >= j0 && px + j1 >= img.cols - 1) j1 -= step;
      if (j1 < j0) continue;
      const int count = (j1 - j0) / step + 1;
      grad_mag.resize(count);
      grad_deg.resize(count);
      Gradients(row, up, down, px + j0, step, count, grad_mag.data(), grad_deg.data());
      for (int j = j0, g = 0; j <= j1; j += step, ++g) {
        const float c_rot = j * cos_t - i * sin_t, r_rot = j * sin_t + i * cos_t;
        float rbin = r_rot + d / 2 - 0.5f, cbin = c_rot + d / 2 - 0.5f;
        if (!(rbin > -1 && rbin < d && cbin > -1 && cbin < d)) continue;
        const float mag = grad_mag[g] * wi * weight[j + radius];
        float obin = (grad_deg[g] - ori) * bins_per_deg;
        const int r0 = cvFloor(rbin), c0 = cvFloor(cbin);
        int o0 = cvFloor(obin);
        rbin -= r0, cbin -= c0, obin -= o0;
        if (o0 < 0) o0 += n;
        if (o0 >= n) o0 -= n;
        // Trilinear: the sample's magnitude over the 2 x 2 x 2 bins around it.
        const float v_r1 = mag * rbin, v_r0 = mag - v_r1;
        const float v_rc11 = v_r1 * cbin, v_rc10 = v_r1 - v_rc11;
        const float v_rc01 = v_r0 * cbin, v_rc00 = v_r0 - v_rc01;
        const float v_rco111 = v_rc11 * obin, v_rco110 = v_rc11 - v_rco111;
        const float v_rco101 = v_rc10 * obin, v_rco100 = v_rc10 - v_rco101;
        const float v_rco011 = v_rc01 * obin, v_rco010 = v_rc01 - v_rco011;
        const float v_rco001 = v_rc00 * obin, v_rco000 = v_rc00 - v_rco001;
        const int idx = ((r0 + 1) * (d + 2) + c0 + 1) * (n + 2) + o0;
        hist[idx] += v_rco000;
        hist[idx + 1] += v_rco001;
        hist[idx + (n + 2)] += v_rco010;
        hist[idx + (n + 3)] += v_rco011;
        hist[idx + (d + 2) * (n + 2)] += v_rco100;
        hist[idx + (d + 2) * (n + 2) + 1] += v_rco101;
        hist[idx + (d + 3) * (n + 2)] += v_rco110;
        hist[idx + (d + 3) * (n + 2) + 1] += v_rco111;
      }
    }
    float* dst = out.ptr<float>(static_cast<int>(k));
    for (int i = 0; i < d; ++i)
      for (int j = 0; j < d; ++j) {
        const int idx = ((i + 1) * (d + 2) + (j + 1)) * (n + 2);
        hist[idx] += hist[idx + n];
        hist[idx + 1] += hist[idx + n + 1];
        for (int b = 0; b < n; ++b) dst[(i * d + j) * n + b] = hist[idx + b];
      }
    float norm2 = 0;
    for (int b = 0; b < len; ++b) norm2 += dst[b] * dst[b];
    const float clamp = std::sqrt(norm2) * kDescriptorClamp;
    norm2 = 0;
    for (int b = 0; b < len; ++b) {
      dst[b] = std::min(dst[b], clamp);
      norm2 += dst[b] * dst[b];
    }
    const float scale = kDescriptorQuantum / std::max(std::sqrt(norm2), FLT_EPSILON);
    for (int b = 0; b < len; ++b) dst[b] = static_cast<float>(cv::saturate_cast<uchar>(dst[b] * scale));
  }
  return out;
}

}  // namespace mgps
