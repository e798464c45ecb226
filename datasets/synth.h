// The synthetic capture generator (DESIGN.md section 6): a camera moved over procedural ground,
// rendered frame by frame with exact ground truth.
//
// A database session follows zig-zag sweeps along x, the camera turned round on return sweeps,
// with small heading, position and height jitter. A test session ("another day") follows a
// different path that crosses the sweeps with any heading, under other exposure and gamma, on
// worn ground (new scratches, dirt) with leaves covering part of the view.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/camera.h"
#include "core/progress.h"
#include "core/rigid2.h"
#include "datasets/capture.h"
#include "datasets/texture.h"

namespace mgps {

// Camera effects; each can be switched off.
struct CameraEffectsOptions {
  // Barrel distortion of a short lens (k1, k2 below).
  bool distortion = true;
  double k1 = -0.04;
  double k2 = 0.01;
  // Ring-light vignetting: fraction of brightness lost in the image corners.
  bool vignetting = true;
  double vignetting_strength = 0.25;
  // Per-frame auto-exposure drift: relative standard deviation of the gain.
  bool exposure = true;
  double exposure_jitter = 0.04;
  // Sensor noise: read noise (8-bit levels, std) plus shot noise (std at full scale).
  bool noise = true;
  double read_noise = 1.5;
  double shot_noise = 3.0;
  // Motion blur along the motion direction, length in pixels.
  bool motion_blur = true;
  double motion_blur_px = 2.0;
  // Defocus: Gaussian blur sigma in pixels.
  bool defocus = true;
  double defocus_sigma_px = 0.6;

  bool Check() const;
};

// What differs on a test day.
struct TestDayOptions {
  // Number of test frames.
  int frames = 100;
  // Distance between consecutive test frames along the path, mm.
  double step_mm = 35.0;
  // Global exposure gain and display gamma of the test day.
  double exposure = 0.85;
  double gamma = 1.15;
  // New scratches and dirt on the ground.
  bool wear = true;
  WearOptions wear_options;
  // Mean fraction of a frame covered by leaves (0 = none).
  double occluded_fraction = 0.05;
  // Leaf length, mm.
  double leaf_length_mm = 45.0;

  bool Check() const;
};

struct SynthOptions {
  // Texture family name (texture.h), ignored when photo is set.
  std::string texture = "asphalt";
  // A photograph to use as the ground instead (area bounded by the photo).
  std::string photo;
  // Ground millimetres per photo pixel.
  double photo_mm_per_px = 0.1;
  // Mapped area in metres.
  double area_width_m = 1.0;
  double area_height_m = 1.0;
  // Seed of the ground; the path and noise use seeds derived from it and the session.
  uint64_t seed = 7;
  // "database" (zig-zag mapping sweep) or "test" (another day, another path).
  std::string session = "database";
  // Frame size and scale (paper: 1280 x 1024 at 0.16 mm per pixel, camera 260 mm high).
  int width = 1280;
  int height = 1024;
  double mm_per_px = 0.16;
  double camera_height_mm = 260.0;
  // Fraction of the frame shared with the next frame along a sweep, and between sweeps.
  double overlap_along = 0.5;
  double overlap_across = 0.4;
  // Database-path jitter: heading (deg, std), position (mm, std), camera height (relative std).
  double heading_jitter_deg = 1.5;
  double position_jitter_mm = 3.0;
  double height_jitter = 0.003;
  // Cart speed (sets timestamps and the motion blur direction), mm/s.
  double speed_mm_s = 150.0;
  // Anti-aliasing: samples per pixel side.
  int supersample = 2;
  // Image file format: png, pgm or tif.
  std::string image_format = "png";
  // Threads for rendering (0 = all).
  int threads = 0;
  CameraEffectsOptions effects;
  TestDayOptions test;

  bool Check() const;
};

// One planned frame: where the camera is and how it moves.
struct PlannedFrame {
  // Map pixels from ideal frame pixels: p_map = scale R p + t (map pixel = mm / mm_per_px).
  Sim2 map_from_frame;
  // Unit direction of motion in the map.
  Eigen::Vector2d motion_in_map = Eigen::Vector2d::UnitX();
  int64_t timestamp_us = 0;
  // Gain of the frame (1 = nominal exposure).
  double exposure = 1.0;
};

// A leaf on the ground (synth.cc).
struct SynthLeaf;

// The ground of a session: texture, plus wear and leaves on a test day.
class SynthGround {
 public:
  SynthGround(const SynthOptions& options, bool test_day);
  // Reflectance in [0, 1]; *occluded is set when a leaf covers the point.
  float Albedo(double x_mm, double y_mm, bool* occluded) const;
  // Extent of a bounded (photo) ground, false for procedural ground.
  bool Bounds(double* width_mm, double* height_mm) const;
  // Gain that brings the ground's mean reflectance to mid-gray: the exposure a camera operator
  // sets for the surface (measured on the mapping day's ground, so a test day keeps it).
  double exposure_gain() const { return exposure_gain_; }

  // The ground over a rectangle (mm) with its occluders indexed, for rendering a frame fast.
  // Points outside the rectangle fall back to SynthGround::Albedo. Keeps a reference to ground.
  class Region {
   public:
    Region(const SynthGround& ground, double x0, double y0, double x1, double y1);
    float Albedo(double x_mm, double y_mm, bool* occluded) const;

   private:
    const SynthGround& ground_;
    double cell_mm_ = 1;
    int64_t i0_ = 0, j0_ = 0;
    int ni_ = 0, nj_ = 0;
    std::vector<std::vector<SynthLeaf>> cells_;
  };

 private:
  std::unique_ptr<GroundTexture> texture_;
  double exposure_gain_ = 1.0;
  struct Leaves;
  std::shared_ptr<const Leaves> leaves_;
};

// The camera a synthetic capture records with (distortion from the effects options).
CameraModel SynthCamera(const SynthOptions& options);

// The frames of a session (no rendering). Deterministic for the options.
std::vector<PlannedFrame> PlanSession(const SynthOptions& options);

// Renders one frame. frame_seed drives noise; *occluded gets the covered fraction.
cv::Mat RenderFrame(const SynthGround& ground, const CameraModel& camera,
                    const SynthOptions& options, bool test_day, const PlannedFrame& frame,
                    uint64_t frame_seed, double* occluded = nullptr);

// Generates the whole capture folder (images, capture.json, frames.csv) in out_dir.
// Rerunning overwrites it; each file is written atomically.
Capture GenerateCapture(const SynthOptions& options, const std::string& out_dir,
                        const ProgressCallback& progress = nullptr);

}  // namespace mgps
