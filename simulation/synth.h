// The synthetic capture generator (docs/design.md section 6): a camera moved over procedural ground,
// rendered frame by frame with exact ground truth.
//
// A database session follows zig-zag sweeps along x, the camera turned round on return sweeps,
// with small heading, position and height jitter. A test session ("another day") follows a
// different path that crosses the sweeps with any heading, under other exposure and gamma, on
// worn ground (new scratches, dirt) with leaves covering part of the view. A test session can
// also have a "hard day" (HardDayOptions): camera height changing per run, a tilted camera seen
// in true perspective, uneven light, shadows, per-frame gain, gamma and noise, blur bursts,
// JPEG artefacts and per-frame occluders, each recorded per frame in frames.csv.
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
#include "simulation/texture.h"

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

// The conditions of a hard day (test sessions only). Each is switchable and off by default, so a
// capture without them is what it was before they existed; `mgps synth --hard-day` switches all
// on with these ranges. "probability" is the chance that a frame has the condition. Every draw
// is a pure function of the seed and the frame (or run) index, so captures do not depend on the
// thread count, and switching one condition does not change the draws of another.
struct HardDayOptions {
  // Camera height per straight run of the path: a scale uniform in 1 +- run_height_range, with
  // per-frame jitter of relative std drawn per run in [min, max] (replaces --height-jitter).
  bool run_height = false;
  double run_height_range = 0.04;
  double frame_height_jitter_min = 0.004;
  double frame_height_jitter_max = 0.006;
  // Tilted camera rendered in true perspective: a mounting tilt fixed for the session (angle
  // uniform in [0, tilt_mount_deg], random direction in the frame) plus rocking per frame
  // (uniform over a disc of radius tilt_rock_deg), degrees.
  bool tilt = false;
  double tilt_mount_deg = 1.5;
  double tilt_rock_deg = 0.5;
  // Off-centre cart light: brightness falls off quadratically from a centre offset from the
  // image centre by up to cart_light_offset half-diagonals, losing [min, max] of it at the
  // farthest corner; random per frame.
  bool cart_light = false;
  double cart_light_min = 0.1;
  double cart_light_max = 0.3;
  double cart_light_offset = 0.4;
  // Sun gradient: a linear brightness ramp across the frame, random direction, [min, max]
  // brightness difference end to end.
  bool sun = false;
  double sun_min = 0.1;
  double sun_max = 0.3;
  // Soft shadows (a half-plane or an elliptic blob with a blurred edge) darkening [min, max].
  bool shadows = false;
  double shadow_probability = 0.25;
  double shadow_min = 0.3;
  double shadow_max = 0.6;
  // Per-frame gain and gamma factors, uniform in [min, max].
  bool frame_gain = false;
  double frame_gain_min = 0.7;
  double frame_gain_max = 1.3;
  bool frame_gamma = false;
  double frame_gamma_min = 0.8;
  double frame_gamma_max = 1.2;
  // Per-frame read noise, std in 8-bit levels uniform in [min, max] (replaces --read-noise).
  bool frame_noise = false;
  double frame_noise_min = 2.0;
  double frame_noise_max = 6.0;
  // Motion blur bursts along the motion, length in px (replaces --motion-blur-px on the frame).
  bool frame_motion_blur = false;
  double frame_motion_blur_probability = 0.45;
  double frame_motion_blur_min_px = 3.0;
  double frame_motion_blur_max_px = 11.0;
  // Defocus with a disc kernel of radius in px (replaces --defocus-sigma-px on the frame).
  bool frame_defocus = false;
  double frame_defocus_probability = 0.2;
  double frame_defocus_min_px = 1.0;
  double frame_defocus_max_px = 3.5;
  // JPEG compression at a quality uniform in [min, max] (encoded and decoded in memory; the
  // file keeps --image-format).
  bool jpeg = false;
  double jpeg_probability = 0.4;
  int jpeg_quality_min = 30;
  int jpeg_quality_max = 85;
  // Dirt and leaves in image space (on the ground right under the camera) covering [min, max]
  // of the frame.
  bool occluders = false;
  double occluder_probability = 0.3;
  double occluder_min = 0.05;
  double occluder_max = 0.3;

  // The switch of each condition above and its flag (`mgps synth --FLAG`), in that order.
  struct Switch {
    const char* flag;
    bool HardDayOptions::*on;
  };
  static const std::vector<Switch>& Switches();
  // Switches every condition on (the --hard-day preset with the ranges above).
  void EnableAll();
  // True when any condition is on.
  bool Any() const;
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
  // Hard-day conditions (all off by default).
  HardDayOptions hard;

  bool Check() const;
};

// What goes wrong on a real mapping sweep (database sessions only; all off by default): frames
// dropped from the sequence (the cart sped up, the disk stalled), frames that show nothing (an
// overexposed or covered lens), and a patch of smooth ground (fresh paint, a filled crack) where
// SIFT finds almost nothing. Positions are drawn from the seed.
struct SweepFaultsOptions {
  // Runs of consecutive frames left out, each gap_frames long (never the first or last frame).
  int gaps = 0;
  int gap_frames = 3;
  // Frames replaced by a flat grey image with sensor noise.
  int blank_frames = 0;
  // Diameter of a disc of smooth ground, mm (0 = none); its texture contrast about the ground's
  // mean is scaled by smooth_contrast, with a soft edge of a tenth of the diameter.
  double smooth_patch_mm = 0.0;
  double smooth_contrast = 0.03;
  // Return sweeps driven backwards: the first N return sweeps keep the camera's heading of the
  // sweep before (the robot reverses instead of turning round).
  int backwards_sweeps = 0;

  bool Any() const { return gaps > 0 || blank_frames > 0 || smooth_patch_mm > 0 || backwards_sweeps > 0; }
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
  // Faults of a mapping sweep (database sessions).
  SweepFaultsOptions faults;

  bool Check() const;
};

// The hard-day conditions of one planned frame (HardDayOptions), as the renderer applies them.
// Neutral values mean "condition absent".
struct HardDayFrame {
  // Tilt of the optical axis from the vertical (radians) and the direction it leans towards
  // (radians from the frame's x axis towards its y axis).
  double tilt = 0.0;
  double tilt_dir = 0.0;
  // Cart light: brightness lost at the farthest corner (0 = none), centre in frame pixels.
  double light = 0.0;
  Eigen::Vector2d light_centre_px = Eigen::Vector2d::Zero();
  // Sun ramp: brightness difference end to end (0 = none), direction of brightening (radians).
  double sun = 0.0;
  double sun_dir = 0.0;
  // Soft shadow: darkening (0 = none) over a half-plane (shadow_blob false: the pixels p with
  // (p - shadow_point) . (cos, sin)(shadow_angle) < 0) or an ellipse centred at shadow_point of
  // radii shadow_radii turned by shadow_angle; the edge is blurred over shadow_edge_px.
  double shadow = 0.0;
  bool shadow_blob = false;
  Eigen::Vector2d shadow_point = Eigen::Vector2d::Zero();
  double shadow_angle = 0.0;
  Eigen::Vector2d shadow_radii = Eigen::Vector2d::Ones();
  double shadow_edge_px = 1.0;
  // Gain and gamma factors (1 = none).
  double gain = 1.0;
  double gamma = 1.0;
  // Read-noise std, 8-bit levels (< 0: the camera effects' --read-noise).
  double noise_sigma = -1.0;
  // Motion blur length and defocus disc radius, px (0: the camera effects' own).
  double motion_blur_px = 0.0;
  double defocus_px = 0.0;
  // JPEG quality (0 = none).
  int jpeg_quality = 0;
  // Target fraction of the frame under image-space occluders (0 = none) and their seed.
  double occluder_target = 0.0;
  uint64_t occluder_seed = 0;
};

// One planned frame: where the camera is and how it moves.
struct PlannedFrame {
  // Map pixels from ideal frame pixels: p_map = scale R p + t (map pixel = mm / mm_per_px).
  // With a tilted camera (hard.tilt > 0) the frame is a perspective view and this similarity is
  // its truth at the image centre: the centre ray hits the ground at map_from_frame * centre,
  // the frame's x axis there points along theta, and scale is the camera height over the
  // nominal height (docs/synthetic.md).
  Sim2 map_from_frame;
  // Unit direction of motion in the map.
  Eigen::Vector2d motion_in_map = Eigen::Vector2d::UnitX();
  int64_t timestamp_us = 0;
  // Gain of the frame (1 = nominal exposure).
  double exposure = 1.0;
  // Hard-day conditions (test sessions with any HardDayOptions condition on).
  bool has_hard_day = false;
  HardDayFrame hard;
};

// The conditions of a planned frame as recorded in frames.csv (occluder_fraction is set by
// RenderFrame, which measures it). All unknown when the frame has no hard-day conditions.
FrameConditions RecordedConditions(const SynthOptions& options, const PlannedFrame& frame);

// Ground mm of an ideal frame pixel of a planned frame, by ray casting through the tilted
// camera (exact perspective; the similarity map_from_frame when the camera is not tilted).
Eigen::Vector2d GroundOfPixel(const SynthOptions& options, const CameraModel& camera,
                              const PlannedFrame& frame, const Eigen::Vector2d& ideal_px);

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

// The hard-day conditions (options.test.hard) of test frame `index` of a session, in straight run
// `run` of its path: sets frame->hard and has_hard_day and, with run_height, the camera height
// (frame->map_from_frame's scale about the frame centre). Each condition is a pure function of
// the seed and the frame (or run) index; PlanSession draws every test frame so, and a simulated
// robot's frames (simulation/path_sim.h) the same way.
void DrawHardDay(const SynthOptions& options, int64_t index, int run, PlannedFrame* frame);

// The frames of a session (no rendering). Deterministic for the options.
std::vector<PlannedFrame> PlanSession(const SynthOptions& options);

// Renders one frame. frame_seed drives noise; *occluded gets the covered fraction (leaves on
// the ground and image-space occluders); *conditions, when given, gets the frame's recorded
// conditions (RecordedConditions with the measured occluder fraction).
cv::Mat RenderFrame(const SynthGround& ground, const CameraModel& camera,
                    const SynthOptions& options, bool test_day, const PlannedFrame& frame,
                    uint64_t frame_seed, double* occluded = nullptr,
                    FrameConditions* conditions = nullptr);

// Generates the whole capture folder (images, capture.json, frames.csv) in out_dir.
// Rerunning overwrites it; each file is written atomically.
Capture GenerateCapture(const SynthOptions& options, const std::string& out_dir,
                        const ProgressCallback& progress = nullptr);

// The `mgps synth` stage: one session of the generator into a capture folder.
struct SynthStageOptions {
  // The capture folder written.
  std::string out;
  // Replace a capture that `out` already holds (its frames.csv); without, it is refused.
  bool force = false;
  // What is generated.
  SynthOptions synth;

  bool Check() const;
};

struct SynthStageSummary {
  size_t frames = 0;
  int width = 0;
  int height = 0;
  double seconds = 0;
};

// Generates the capture (progress: loop "frames"). Throws UsageError, before any work, for an
// `out` that is the photo, or that holds a capture and force is off; with force the old
// capture.json and frames.csv go first, so a run killed halfway leaves no capture rather than
// old rows over new images.
SynthStageSummary RunSynthStage(const SynthStageOptions& options, const StageProgress& progress = {});

}  // namespace mgps
