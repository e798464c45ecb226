// Photometric compensation of the mosaic: a flat field (vignetting and any light pattern fixed to
// the camera) estimated from the map frames themselves, and a gain per frame from the overlaps,
// so that the mosaic shows the ground and not the grid of frames.
//
// Flat field: every frame, reduced by 4 and divided by its mean, is summed; over many frames at
// different places the ground's texture averages out and what stays is the camera's. A 2-D
// polynomial of low degree fitted to that mean (observed pixel coordinates) is the flat field,
// normalised to mean 1. Gains: for each pair of frames whose footprints overlap (by the poses), a
// grid of points of one frame is carried into the other; the mean flat-corrected value of both
// over the points they share gives log(g_a) - log(g_b) = log(mean_b / mean_a), weighted by the
// points shared. A weak prior pulls each log gain to 0 (it fixes the overall level and frames
// that overlap nothing); the sparse least-squares solution gives the gains. A rendered value is
// raw * gain / flat.
#pragma once

#include <vector>

#include <opencv2/core.hpp>

#include "core/camera.h"
#include "core/progress.h"
#include "core/rigid2.h"

namespace mgps {

struct MosaicFrame;

struct PhotometryOptions {
  // Estimate the flat field (else 1 everywhere).
  bool flat_field = true;
  // Total degree of its 2-D polynomial in the normalised pixel coordinates (0-6).
  int flat_degree = 4;
  // Estimate a gain per frame from the overlaps (else 1).
  bool gains = true;
  // Points per frame side carried into an overlapping frame.
  int grid = 16;
  // A pair counts when at least this fraction of the grid lies in both frames.
  double min_shared = 0.1;
  // Weight of the prior log(gain) = 0, relative to one shared point.
  double prior = 1.0;
  // Threads (0 = all).
  int threads = 0;

  bool Check() const;
};

struct Photometry {
  // Flat field at the camera's size (CV_32F, mean 1); empty = none.
  cv::Mat flat;
  // Gain per frame (same order as the frames given); empty = all 1.
  std::vector<double> gain;
  // Flat field at the corners over its value at the centre (1 = none).
  double corner_ratio = 1.0;
  // Overlapping pairs used, and the RMS difference of the two frames' values at their shared
  // points (8-bit levels, on frames reduced by 8) before and after compensation.
  size_t pairs = 0;
  double overlap_rms_before = 0.0;
  double overlap_rms_after = 0.0;

  // Factor for frame k at observed pixel (x, y): gain / flat.
  float Factor(size_t k, double x, double y) const;
};

// Estimates both from the frames' images (each read once, kept at 1/8 size) and poses.
Photometry EstimatePhotometry(const CameraModel& camera, const std::vector<MosaicFrame>& frames,
                              const PhotometryOptions& options, const ProgressCallback& progress = nullptr);

}  // namespace mgps
