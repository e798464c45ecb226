// mgps's own SIFT scale space (Lowe, "Distinctive Image Features from Scale-Invariant
// Keypoints", IJCV 2004), for the fast feature step of SiftOptions::first_octave = 0.
//
// OpenCV's SIFT always works on the image upsampled by 2 in its first octave and orients and
// describes every keypoint it detects; for a fixed camera height over ground texture neither is
// needed. This scale space starts at the image it is given (octave 0, no upsampling), computes
// only `octaves` octaves, and splits detection into steps so that the caller chooses which
// keypoints to keep before paying for their orientation and descriptor:
//   Detect    DoG extrema, refined to sub-pixel and sub-layer position, contrast and edge
//             tests (Lowe sections 3-4), in the OpenCV KeyPoint convention (pt in image px,
//             size = 2 sigma, response = |DoG| at the extremum);
//   Orient    the dominant gradient orientations of each (36-bin histogram, every peak within
//             80 % of the highest: one keypoint per peak; section 5), angle in OpenCV degrees;
//   Describe  the 4 x 4 x 8 gradient histograms of each (section 6), unit L2 norm, components
//             clamped at 0.2 and renormalised, quantized to 512 x v in [0, 255] as OpenCV does.
// The constants are Lowe's (and OpenCV's; the blurs' kernels are cut at 3 sigma instead of 4), so
// descriptors are interchangeable with OpenCV's for the same keypoint (tests/core/
// sift_scale_space_test.cc measures how close).
// Deterministic: single-threaded, fixed summation order.
#pragma once

#include <vector>

#include <opencv2/core.hpp>

namespace mgps {

class SiftScaleSpace {
 public:
  // image: 8-bit single channel, at least 16 px per side. octave_layers: layers per octave
  // (Lowe: 3); sigma: blur of each octave's first layer (1.6), the input assumed blurred by 0.5;
  // octaves: how many to build (0 = every octave down to 8 px on the shorter side).
  SiftScaleSpace(const cv::Mat& image, int octave_layers, double sigma, int octaves);

  int octaves() const { return octaves_; }

  // Keypoints of |DoG| above contrast_threshold / octave_layers (OpenCV's units: intensities in
  // [0, 1]) with an edge ratio below edge_threshold; angle unset (-1). The octave and integer
  // layer are packed in KeyPoint::octave (octave + 256 * layer) for Orient and Describe.
  std::vector<cv::KeyPoint> Detect(double contrast_threshold, double edge_threshold) const;

  // Each keypoint once per dominant orientation (in the order given, peaks by bin). Every pixel
  // of the window counts (sampling every second one, as Describe may, moved the angles by 1.6
  // deg median and 7 deg at the 90th percentile on a test texture: not worth its 3 ms).
  std::vector<cv::KeyPoint> Orient(const std::vector<cv::KeyPoint>& keypoints) const;

  // N x 128 CV_32F descriptors (values 0..255, as OpenCV's CV_32F SIFT output) of keypoints
  // that Orient returned. step: the window sampled every `step` px of the keypoint's octave
  // (1 = every pixel, Lowe's and OpenCV's; 2 = a quarter of the samples: the layers are blurred
  // by 2 px and more, so the histograms change little, measured in sift_scale_space_test).
  cv::Mat Describe(const std::vector<cv::KeyPoint>& keypoints, int step = 1) const;

 private:
  const cv::Mat& Gaussian(int octave, int layer) const { return gauss_[octave * (layers_ + 3) + layer]; }
  const cv::Mat& Dog(int octave, int layer) const { return dog_[octave * (layers_ + 2) + layer]; }
  // A keypoint in the octave it was found in: the Gaussian image of its layer, its scale there
  // (half its size, in octave px) and its pixel.
  struct OctavePoint {
    const cv::Mat& img;
    float scl;
    int px, py;
  };
  OctavePoint AtOctave(const cv::KeyPoint& kp) const;

  int layers_ = 3;
  double sigma_ = 1.6;
  int octaves_ = 0;
  std::vector<cv::Mat> gauss_;  // octaves x (layers + 3), CV_32F, intensities 0..255
  std::vector<cv::Mat> dog_;    // octaves x (layers + 2)
};

}  // namespace mgps
