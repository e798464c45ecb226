#include "simulation/synth.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <iostream>
#include <map>
#include <mutex>
#include <random>

#include <Eigen/Geometry>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/binary_io.h"
#include "core/deblur.h"
#include "core/error.h"
#include "core/image_io.h"
#include "core/log.h"
#include "core/options.h"
#include "core/parallel.h"
#include "simulation/noise.h"

namespace mgps {
namespace fs = std::filesystem;

namespace {

constexpr uint64_t kPathLayer = 101;
constexpr uint64_t kTestPathLayer = 102;
constexpr uint64_t kWearLayer = 103;
constexpr uint64_t kLeafLayer = 104;
constexpr uint64_t kNoiseLayer = 105;
constexpr uint64_t kFaultLayer = 106;
// Hard-day draws: one layer per condition, so that switching one leaves the others' draws.
constexpr uint64_t kRunHeightLayer = 120;
constexpr uint64_t kFrameHeightLayer = 121;
constexpr uint64_t kTiltMountLayer = 122;
constexpr uint64_t kTiltRockLayer = 123;
constexpr uint64_t kCartLightLayer = 124;
constexpr uint64_t kSunLayer = 125;
constexpr uint64_t kShadowLayer = 126;
constexpr uint64_t kGainLayer = 127;
constexpr uint64_t kGammaLayer = 128;
constexpr uint64_t kFrameNoiseLayer = 129;
constexpr uint64_t kMotionBlurLayer = 130;
constexpr uint64_t kDefocusLayer = 131;
constexpr uint64_t kJpegLayer = 132;
constexpr uint64_t kOccluderLayer = 133;

bool Fail(const char* who, const char* what) {
  std::cerr << who << ": " << what << "\n";
  return false;
}

// Leaf outline: half width along the leaf axis u in [-1, 1] is (w/2) (1 - u^2)^0.8, so the area
// is 0.707 * length * width.
constexpr double kLeafShapeExponent = 0.8;
constexpr double kLeafAreaFactor = 0.707;
constexpr double kLeafWidthRatio = 0.42;
// Mean image level (fraction of full scale) the exposure is set for.
constexpr double kTargetMeanLevel = 0.42;

}  // namespace

bool CameraEffectsOptions::Check() const {
  if (!(std::abs(k1) < 1 && std::abs(k2) < 1)) return Fail("effects", "k1, k2 must be in (-1, 1)");
  if (!(vignetting_strength >= 0 && vignetting_strength < 1))
    return Fail("effects", "vignetting-strength must be in [0, 1)");
  if (!(exposure_jitter >= 0 && exposure_jitter < 0.5))
    return Fail("effects", "exposure-jitter must be in [0, 0.5)");
  if (!(read_noise >= 0 && shot_noise >= 0)) return Fail("effects", "noise levels must be >= 0");
  if (!(motion_blur_px >= 0 && motion_blur_px <= 50))
    return Fail("effects", "motion-blur-px must be in [0, 50]");
  if (!(defocus_sigma_px >= 0 && defocus_sigma_px <= 20))
    return Fail("effects", "defocus-sigma-px must be in [0, 20]");
  return true;
}

const std::vector<HardDayOptions::Switch>& HardDayOptions::Switches() {
  static const std::vector<Switch> switches = {{"run-height", &HardDayOptions::run_height},
                                               {"tilt", &HardDayOptions::tilt},
                                               {"cart-light", &HardDayOptions::cart_light},
                                               {"sun", &HardDayOptions::sun},
                                               {"shadows", &HardDayOptions::shadows},
                                               {"frame-gain", &HardDayOptions::frame_gain},
                                               {"frame-gamma", &HardDayOptions::frame_gamma},
                                               {"frame-noise", &HardDayOptions::frame_noise},
                                               {"frame-motion-blur", &HardDayOptions::frame_motion_blur},
                                               {"frame-defocus", &HardDayOptions::frame_defocus},
                                               {"jpeg", &HardDayOptions::jpeg},
                                               {"occluders", &HardDayOptions::occluders}};
  return switches;
}

void HardDayOptions::EnableAll() {
  for (const Switch& s : Switches()) this->*s.on = true;
}

bool HardDayOptions::Any() const {
  return std::any_of(Switches().begin(), Switches().end(), [this](const Switch& s) { return this->*s.on; });
}

bool HardDayOptions::Check() const {
  auto range = [](double lo, double hi, double min, double max) {
    return lo >= min && lo <= hi && hi <= max;
  };
  auto probability = [](double p) { return p >= 0 && p <= 1; };
  if (!(run_height_range >= 0 && run_height_range < 0.5))
    return Fail("hard day", "run-height-range must be in [0, 0.5)");
  if (!range(frame_height_jitter_min, frame_height_jitter_max, 0, 0.1))
    return Fail("hard day", "frame-height-jitter-min/max must satisfy 0 <= min <= max <= 0.1");
  if (!(tilt_mount_deg >= 0 && tilt_rock_deg >= 0 && tilt_mount_deg + tilt_rock_deg <= 15))
    return Fail("hard day", "tilt-mount-deg and tilt-rock-deg must be >= 0 with a sum <= 15");
  if (!range(cart_light_min, cart_light_max, 0, 0.95) || !(cart_light_offset >= 0 && cart_light_offset <= 2))
    return Fail("hard day", "cart-light-min/max must be in [0, 0.95], cart-light-offset in [0, 2]");
  if (!range(sun_min, sun_max, 0, 1.5)) return Fail("hard day", "sun-min/max must be in [0, 1.5]");
  if (!probability(shadow_probability) || !range(shadow_min, shadow_max, 0, 0.95))
    return Fail("hard day", "shadow-probability must be in [0, 1], shadow-min/max in [0, 0.95]");
  if (!range(frame_gain_min, frame_gain_max, 0.05, 5))
    return Fail("hard day", "frame-gain-min/max must be in [0.05, 5]");
  if (!range(frame_gamma_min, frame_gamma_max, 0.2, 5))
    return Fail("hard day", "frame-gamma-min/max must be in [0.2, 5]");
  if (!range(frame_noise_min, frame_noise_max, 0, 50))
    return Fail("hard day", "frame-noise-min/max must be in [0, 50]");
  if (!probability(frame_motion_blur_probability) ||
      !range(frame_motion_blur_min_px, frame_motion_blur_max_px, 0, 50))
    return Fail("hard day", "frame-motion-blur-probability in [0, 1], -min/max-px in [0, 50]");
  if (!probability(frame_defocus_probability) || !range(frame_defocus_min_px, frame_defocus_max_px, 0, 20))
    return Fail("hard day", "frame-defocus-probability in [0, 1], -min/max-px in [0, 20]");
  if (!probability(jpeg_probability) || jpeg_quality_min < 1 || jpeg_quality_min > jpeg_quality_max ||
      jpeg_quality_max > 100)
    return Fail("hard day", "jpeg-probability in [0, 1], 1 <= jpeg-quality-min <= max <= 100");
  if (!probability(occluder_probability) || !range(occluder_min, occluder_max, 0, 0.9))
    return Fail("hard day", "occluder-probability in [0, 1], occluder-min/max in [0, 0.9]");
  return true;
}

bool TestDayOptions::Check() const {
  if (frames < 1) return Fail("test day", "test-frames must be >= 1");
  if (!(step_mm > 0)) return Fail("test day", "test-step-mm must be positive");
  if (!(exposure > 0.05 && exposure < 5)) return Fail("test day", "test-exposure must be in (0.05, 5)");
  if (!(gamma > 0.2 && gamma < 5)) return Fail("test day", "test-gamma must be in (0.2, 5)");
  if (!(occluded_fraction >= 0 && occluded_fraction < 0.95))
    return Fail("test day", "occluded-fraction must be in [0, 0.95)");
  if (!(leaf_length_mm > 1)) return Fail("test day", "leaf-length-mm must be > 1");
  if (!hard.Check()) return false;
  return !wear || wear_options.Check();
}

bool SweepFaultsOptions::Check() const {
  if (gaps < 0 || gaps > 1000 || gap_frames < 1 || gap_frames > 1000 || blank_frames < 0 || blank_frames > 100000)
    return Fail("faults", "gaps in [0, 1000], gap-frames in [1, 1000], blank-frames in [0, 100000]");
  if (!(smooth_patch_mm >= 0 && smooth_patch_mm < 1e6)) return Fail("faults", "smooth-patch-mm must be >= 0");
  if (!(smooth_contrast >= 0 && smooth_contrast <= 1)) return Fail("faults", "smooth-contrast must be in [0, 1]");
  if (backwards_sweeps < 0 || backwards_sweeps > 100000) return Fail("faults", "backwards-sweeps must be in [0, 100000]");
  return true;
}

bool SynthOptions::Check() const {
  if (photo.empty()) {
    try {
      ParseTextureFamily(texture);
    } catch (const std::exception& e) {
      std::cerr << "synth: " << e.what() << "\n";
      return false;
    }
  } else if (!(photo_mm_per_px > 0)) {
    return Fail("synth", "photo-mm-per-px must be positive");
  }
  if (!(area_width_m > 0 && area_height_m > 0 && area_width_m < 1000 && area_height_m < 1000))
    return Fail("synth", "area must be positive (metres, e.g. 1.0x1.0)");
  if (session != "database" && session != "test")
    return Fail("synth", "session must be 'database' or 'test'");
  if (width < 32 || height < 32 || width > 16384 || height > 16384)
    return Fail("synth", "width and height must be in [32, 16384]");
  if (!(mm_per_px > 0)) return Fail("synth", "mm-per-px must be positive");
  if (!(camera_height_mm > 0)) return Fail("synth", "camera-height-mm must be positive");
  if (!(overlap_along >= 0 && overlap_along < 0.95 && overlap_across >= 0 && overlap_across < 0.95))
    return Fail("synth", "overlaps must be in [0, 0.95)");
  if (!(heading_jitter_deg >= 0 && position_jitter_mm >= 0 && height_jitter >= 0 &&
        height_jitter < 0.2))
    return Fail("synth", "jitters must be >= 0 (height-jitter < 0.2)");
  if (!(speed_mm_s > 0)) return Fail("synth", "speed-mm-s must be positive");
  if (supersample < 1 || supersample > 8) return Fail("synth", "supersample must be in [1, 8]");
  if (image_format != "png" && image_format != "pgm" && image_format != "tif")
    return Fail("synth", "image-format must be png, pgm or tif");
  if (faults.Any() && session != "database") return Fail("synth", "sweep faults are for database sessions");
  return effects.Check() && test.Check() && faults.Check();
}

// Leaves lying on the ground on a test day: cells of about one leaf length, each holding a
// Poisson number of leaves whose centres lie in the cell; a point checks its 3x3 cells.
struct SynthLeaf {
  double x, y;      // centre, mm
  double c, s;      // cos, sin of the leaf axis
  double half_len;  // mm
  double width;     // mm
  double depth;     // stacking order: the largest depth is on top
  double tone;      // albedo
};

struct SynthGround::Leaves {
  double cell_mm;
  double mean_per_cell;
  double length_mm;
  uint64_t seed;

  void CellLeaves(int64_t i, int64_t j, std::vector<SynthLeaf>* out) const {
    CellRng rng(HashCell(i, j, seed));
    const int n = PoissonFromUniform(mean_per_cell, rng.Uniform(), 8);
    for (int k = 0; k < n; ++k) {
      SynthLeaf l;
      l.x = (i + rng.Uniform()) * cell_mm;
      l.y = (j + rng.Uniform()) * cell_mm;
      const double angle = rng.Uniform(0, 2 * M_PI);
      l.c = std::cos(angle);
      l.s = std::sin(angle);
      const double len = length_mm * rng.Uniform(0.75, 1.25);
      l.half_len = 0.5 * len;
      l.width = len * kLeafWidthRatio * rng.Uniform(0.8, 1.2);
      l.depth = rng.Uniform();
      l.tone = rng.Uniform(0.18, 0.55);
      out->push_back(l);
    }
  }

  // Leaves whose centre cell is within one cell of (i, j): all that can cover that cell.
  void NearbyLeaves(int64_t i, int64_t j, std::vector<SynthLeaf>* out) const {
    for (int64_t b = j - 1; b <= j + 1; ++b)
      for (int64_t a = i - 1; a <= i + 1; ++a) CellLeaves(a, b, out);
  }
};

namespace {

// Shades the topmost leaf of `leaves` covering (x, y); false if none does.
bool ShadeLeaves(const std::vector<SynthLeaf>& leaves, double x, double y, float* albedo) {
  double best_depth = -1;
  for (const SynthLeaf& l : leaves) {
    const double dx = x - l.x, dy = y - l.y;
    if (dx * dx + dy * dy >= l.half_len * l.half_len || l.depth <= best_depth) continue;
    const double u = (l.c * dx + l.s * dy) / l.half_len;
    const double v = -l.s * dx + l.c * dy;
    const double half_width = 0.5 * l.width * std::pow(1.0 - u * u, kLeafShapeExponent);
    if (std::abs(v) >= half_width) continue;
    // Midrib and side veins: thin darker lines, so a leaf is not a flat blob.
    double shade = l.tone;
    if (std::abs(v) < 0.25) shade *= 0.8;
    const double vein_phase = std::abs(v) * 0.35 - u * l.half_len * 0.24;
    if (std::abs(vein_phase - std::round(vein_phase)) < 0.06) shade *= 0.88;
    best_depth = l.depth;
    *albedo = static_cast<float>(shade * (0.92 + 0.08 * (1.0 - std::abs(u))));
  }
  return best_depth >= 0;
}

// A disc of smooth ground: the texture's contrast about its mean scaled down, with a soft edge.
class SmoothPatchTexture : public GroundTexture {
 public:
  SmoothPatchTexture(std::unique_ptr<GroundTexture> base, const Eigen::Vector2d& centre_mm, double diameter_mm,
                     double mean, double contrast)
      : base_(std::move(base)), centre_(centre_mm), radius_(0.5 * diameter_mm), edge_(0.1 * diameter_mm),
        mean_(mean), contrast_(contrast) {}
  float Albedo(double x_mm, double y_mm) const override {
    const float a = base_->Albedo(x_mm, y_mm);
    const double d = (Eigen::Vector2d(x_mm, y_mm) - centre_).norm();
    if (d >= radius_) return a;
    const double t = std::clamp((radius_ - d) / std::max(edge_, 1e-9), 0.0, 1.0);
    const double w = t * t * (3 - 2 * t);  // smoothstep: 0 at the rim, 1 inside the edge
    const double smooth = mean_ + contrast_ * (a - mean_);
    return static_cast<float>((1 - w) * a + w * smooth);
  }
  bool Bounds(double* width_mm, double* height_mm) const override { return base_->Bounds(width_mm, height_mm); }

 private:
  std::unique_ptr<GroundTexture> base_;
  Eigen::Vector2d centre_;
  double radius_, edge_, mean_, contrast_;
};

}  // namespace

SynthGround::Region::Region(const SynthGround& ground, double x0, double y0, double x1, double y1)
    : ground_(ground) {
  if (!ground.leaves_) return;
  const Leaves& leaves = *ground.leaves_;
  cell_mm_ = leaves.cell_mm;
  i0_ = static_cast<int64_t>(std::floor(x0 / cell_mm_));
  j0_ = static_cast<int64_t>(std::floor(y0 / cell_mm_));
  ni_ = static_cast<int>(std::floor(x1 / cell_mm_) - i0_) + 1;
  nj_ = static_cast<int>(std::floor(y1 / cell_mm_) - j0_) + 1;
  cells_.resize(static_cast<size_t>(ni_) * nj_);
  for (int j = 0; j < nj_; ++j)
    for (int i = 0; i < ni_; ++i) leaves.NearbyLeaves(i0_ + i, j0_ + j, &cells_[j * ni_ + i]);
}

float SynthGround::Region::Albedo(double x_mm, double y_mm, bool* occluded) const {
  if (!cells_.empty()) {
    const int i = static_cast<int>(std::floor(x_mm / cell_mm_) - i0_);
    const int j = static_cast<int>(std::floor(y_mm / cell_mm_) - j0_);
    float albedo = 0;
    if (i >= 0 && j >= 0 && i < ni_ && j < nj_) {
      if (ShadeLeaves(cells_[j * ni_ + i], x_mm, y_mm, &albedo)) {
        *occluded = true;
        return albedo;
      }
      *occluded = false;
      return ground_.texture_->Albedo(x_mm, y_mm);
    }
  }
  return ground_.Albedo(x_mm, y_mm, occluded);
}

SynthGround::SynthGround(const SynthOptions& options, bool test_day) {
  if (!options.photo.empty()) {
    texture_ = MakePhotoTexture(options.photo, options.photo_mm_per_px);
  } else {
    texture_ = MakeGroundTexture(ParseTextureFamily(options.texture), options.seed);
  }
  {
    double w = 400.0, h = 400.0;
    texture_->Bounds(&w, &h);
    double sum = 0;
    const int n = 96;
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) sum += texture_->Albedo((i + 0.37) * w / n, (j + 0.61) * h / n);
    const double mean = sum / (n * n);
    exposure_gain_ = std::clamp(kTargetMeanLevel / std::max(mean, 1e-3), 0.25, 4.0);
    if (options.faults.smooth_patch_mm > 0) {
      // Anywhere in the middle half of the mapped area.
      double aw = options.area_width_m * 1000.0, ah = options.area_height_m * 1000.0;
      if (texture_->Bounds(&w, &h)) aw = std::min(aw, w), ah = std::min(ah, h);
      std::mt19937_64 rng(SubSeed(options.seed, kFaultLayer));
      std::uniform_real_distribution<double> u(0.25, 0.75);
      const Eigen::Vector2d centre(aw * u(rng), ah * u(rng));
      texture_ = std::make_unique<SmoothPatchTexture>(std::move(texture_), centre, options.faults.smooth_patch_mm,
                                                      mean, options.faults.smooth_contrast);
    }
  }
  if (!test_day) return;
  if (options.test.wear) {
    WearOptions wear = options.test.wear_options;
    wear.seed = SubSeed(options.seed ^ wear.seed, kWearLayer);
    texture_ = MakeWornTexture(std::move(texture_), wear);
  }
  if (options.test.occluded_fraction > 0) {
    auto leaves = std::make_shared<Leaves>();
    leaves->length_mm = options.test.leaf_length_mm;
    leaves->cell_mm = 1.3 * options.test.leaf_length_mm;
    const double area = kLeafAreaFactor * kLeafWidthRatio * leaves->length_mm * leaves->length_mm;
    const double density = -std::log(1.0 - options.test.occluded_fraction) / area;
    leaves->mean_per_cell = density * leaves->cell_mm * leaves->cell_mm;
    leaves->seed = SubSeed(options.seed, kLeafLayer);
    leaves_ = leaves;
  }
}

float SynthGround::Albedo(double x_mm, double y_mm, bool* occluded) const {
  if (leaves_) {
    std::vector<SynthLeaf> nearby;
    leaves_->NearbyLeaves(static_cast<int64_t>(std::floor(x_mm / leaves_->cell_mm)),
                          static_cast<int64_t>(std::floor(y_mm / leaves_->cell_mm)), &nearby);
    float albedo = 0;
    if (ShadeLeaves(nearby, x_mm, y_mm, &albedo)) {
      if (occluded) *occluded = true;
      return albedo;
    }
  }
  if (occluded) *occluded = false;
  return texture_->Albedo(x_mm, y_mm);
}

bool SynthGround::Bounds(double* width_mm, double* height_mm) const {
  return texture_->Bounds(width_mm, height_mm);
}

CameraModel SynthCamera(const SynthOptions& options) {
  CameraModel camera = CameraModel::Nominal(options.width, options.height, options.mm_per_px,
                                            options.camera_height_mm);
  if (options.effects.distortion) {
    camera.k1 = options.effects.k1;
    camera.k2 = options.effects.k2;
  }
  return camera;
}

namespace {

// The mapped area in mm, bounded by a photo ground.
void SessionArea(const SynthOptions& options, double* w, double* h) {
  *w = options.area_width_m * 1000.0;
  *h = options.area_height_m * 1000.0;
  if (!options.photo.empty()) {
    SynthGround ground(options, false);
    double pw = 0, ph = 0;
    if (ground.Bounds(&pw, &ph)) {
      *w = std::min(*w, pw);
      *h = std::min(*h, ph);
    }
  }
  const double fw = options.width * options.mm_per_px, fh = options.height * options.mm_per_px;
  if (*w < fw || *h < fh) {
    throw UsageError("synth: the area (" + std::to_string(*w) + " x " + std::to_string(*h) +
                     " mm) is smaller than one frame (" + std::to_string(fw) + " x " +
                     std::to_string(fh) + " mm)");
  }
}

// Positions from lo to hi (inclusive) at most `step` apart, evenly spread.
std::vector<double> EvenPositions(double lo, double hi, double step) {
  if (hi - lo < 1e-9) return {0.5 * (lo + hi)};
  const int n = static_cast<int>(std::ceil((hi - lo) / step - 1e-9)) + 1;
  std::vector<double> p(n);
  for (int i = 0; i < n; ++i) p[i] = lo + (hi - lo) * i / (n - 1);
  return p;
}

PlannedFrame MakeFrame(const SynthOptions& options, const Eigen::Vector2d& centre_mm,
                       double heading, double scale, const Eigen::Vector2d& motion,
                       double distance_mm, double exposure) {
  PlannedFrame f;
  const Eigen::Vector2d centre_px(0.5 * (options.width - 1), 0.5 * (options.height - 1));
  f.map_from_frame.scale = scale;
  f.map_from_frame.theta = WrapAngle(heading);
  const Eigen::Vector2d centre_map = centre_mm / options.mm_per_px;
  f.map_from_frame.t = Eigen::Vector2d::Zero();
  f.map_from_frame.t = centre_map - f.map_from_frame * centre_px;
  f.motion_in_map = motion.normalized();
  f.timestamp_us = static_cast<int64_t>(distance_mm / options.speed_mm_s * 1e6);
  f.exposure = exposure;
  return f;
}

// A standard normal from a hash (Box-Muller on two 53-bit uniforms).
double NormalFromHash(uint64_t h) {
  const double u1 = std::max(UnitFromHash(h), 1e-300);
  const double u2 = UnitFromHash(Mix64(h ^ 0x5851f42d4c957f2dULL));
  return std::sqrt(-2.0 * std::log(u1)) * std::cos(2 * M_PI * u2);
}

// Keeps the frame centre where it is while changing the scale (camera height).
void SetScaleAboutCentre(const SynthOptions& options, double scale, PlannedFrame* f) {
  const Eigen::Vector2d centre_px(0.5 * (options.width - 1), 0.5 * (options.height - 1));
  const Eigen::Vector2d centre_map = f->map_from_frame * centre_px;
  f->map_from_frame.scale = scale;
  f->map_from_frame.t = Eigen::Vector2d::Zero();
  f->map_from_frame.t = centre_map - f->map_from_frame * centre_px;
}

}  // namespace

void DrawHardDay(const SynthOptions& options, int64_t k, int run, PlannedFrame* frame) {
  PlannedFrame& f = *frame;
  const HardDayOptions& o = options.test.hard;
  const uint64_t seed = options.seed;
  auto stream = [&](uint64_t layer, int64_t i) { return CellRng(HashCell(i, SubSeed(seed, layer))); };
  const double w = options.width, h = options.height;
  const double half_diagonal = 0.5 * std::hypot(w, h);
  constexpr double kRad = M_PI / 180.0;
  // The mounting tilt, in the frame's axes: fixed for the session.
  CellRng mount = stream(kTiltMountLayer, 0);
  const double mount_angle = o.tilt_mount_deg * kRad * mount.Uniform();
  const double mount_dir = 2 * M_PI * mount.Uniform();
  const Eigen::Vector2d mount_tilt = mount_angle * Eigen::Vector2d(std::cos(mount_dir), std::sin(mount_dir));
  HardDayFrame& d = f.hard;
  f.has_hard_day = true;
  if (o.run_height) {
    CellRng r = stream(kRunHeightLayer, run);
    const double run_scale = 1.0 + o.run_height_range * (2 * r.Uniform() - 1);
    const double sigma = r.Uniform(o.frame_height_jitter_min, o.frame_height_jitter_max);
    const double n = NormalFromHash(HashCell(k, SubSeed(seed, kFrameHeightLayer)));
    SetScaleAboutCentre(options, run_scale * (1.0 + sigma * n), &f);
  }
  if (o.tilt) {
    CellRng r = stream(kTiltRockLayer, k);
    const double rock = o.tilt_rock_deg * kRad * std::sqrt(r.Uniform());
    const double rock_dir = 2 * M_PI * r.Uniform();
    const Eigen::Vector2d v = mount_tilt + rock * Eigen::Vector2d(std::cos(rock_dir), std::sin(rock_dir));
    d.tilt = v.norm();
    d.tilt_dir = d.tilt > 0 ? std::atan2(v.y(), v.x()) : 0.0;
  }
  if (o.cart_light) {
    CellRng r = stream(kCartLightLayer, k);
    d.light = r.Uniform(o.cart_light_min, o.cart_light_max);
    const double off = o.cart_light_offset * half_diagonal * std::sqrt(r.Uniform());
    const double dir = 2 * M_PI * r.Uniform();
    d.light_centre_px = Eigen::Vector2d(0.5 * (w - 1) + off * std::cos(dir), 0.5 * (h - 1) + off * std::sin(dir));
  }
  if (o.sun) {
    CellRng r = stream(kSunLayer, k);
    d.sun = r.Uniform(o.sun_min, o.sun_max);
    d.sun_dir = 2 * M_PI * r.Uniform();
  }
  if (o.shadows) {
    CellRng r = stream(kShadowLayer, k);
    if (r.Bernoulli(o.shadow_probability)) {
      d.shadow = r.Uniform(o.shadow_min, o.shadow_max);
      d.shadow_blob = r.Bernoulli(0.5);
      // The edge crosses the middle part of the frame, so the shadow covers part of it.
      d.shadow_point = Eigen::Vector2d(w * r.Uniform(0.25, 0.75), h * r.Uniform(0.25, 0.75));
      d.shadow_angle = 2 * M_PI * r.Uniform();
      d.shadow_radii = std::min(w, h) * Eigen::Vector2d(r.Uniform(0.2, 0.6), r.Uniform(0.15, 0.4));
      d.shadow_edge_px = half_diagonal * r.Uniform(0.02, 0.12);
    }
  }
  if (o.frame_gain) d.gain = stream(kGainLayer, k).Uniform(o.frame_gain_min, o.frame_gain_max);
  if (o.frame_gamma) d.gamma = stream(kGammaLayer, k).Uniform(o.frame_gamma_min, o.frame_gamma_max);
  if (o.frame_noise) d.noise_sigma = stream(kFrameNoiseLayer, k).Uniform(o.frame_noise_min, o.frame_noise_max);
  if (o.frame_motion_blur) {
    CellRng r = stream(kMotionBlurLayer, k);
    if (r.Bernoulli(o.frame_motion_blur_probability))
      d.motion_blur_px = r.Uniform(o.frame_motion_blur_min_px, o.frame_motion_blur_max_px);
  }
  if (o.frame_defocus) {
    CellRng r = stream(kDefocusLayer, k);
    if (r.Bernoulli(o.frame_defocus_probability))
      d.defocus_px = r.Uniform(o.frame_defocus_min_px, o.frame_defocus_max_px);
  }
  if (o.jpeg) {
    CellRng r = stream(kJpegLayer, k);
    if (r.Bernoulli(o.jpeg_probability)) {
      d.jpeg_quality = std::min(o.jpeg_quality_max,
                                o.jpeg_quality_min + static_cast<int>(r.Uniform() *
                                                                      (o.jpeg_quality_max - o.jpeg_quality_min + 1)));
    }
  }
  if (o.occluders) {
    CellRng r = stream(kOccluderLayer, k);
    if (r.Bernoulli(o.occluder_probability)) {
      d.occluder_target = r.Uniform(o.occluder_min, o.occluder_max);
      d.occluder_seed = r.NextU64();
    }
  }
}

namespace {

// The hard-day draws of every test frame (HardDayOptions), frame by frame (DrawHardDay).
void PlanHardDay(const SynthOptions& options, const std::vector<int>& run_of_frame,
                 std::vector<PlannedFrame>* frames) {
  for (size_t i = 0; i < frames->size(); ++i)
    DrawHardDay(options, static_cast<int64_t>(i), run_of_frame[i], &(*frames)[i]);
}

}  // namespace

std::vector<PlannedFrame> PlanSession(const SynthOptions& options) {
  double area_w, area_h;
  SessionArea(options, &area_w, &area_h);
  const double fw = options.width * options.mm_per_px, fh = options.height * options.mm_per_px;
  const bool test_day = options.session == "test";
  std::mt19937_64 rng(SubSeed(options.seed, test_day ? kTestPathLayer : kPathLayer));
  std::normal_distribution<double> normal(0.0, 1.0);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  const double heading_sigma = options.heading_jitter_deg * M_PI / 180.0;
  double exposure_state = 0.0;
  auto next_exposure = [&]() {
    if (!options.effects.exposure) return 1.0;
    // AR(1) drift of the auto exposure, stationary std = exposure_jitter.
    exposure_state = 0.9 * exposure_state + std::sqrt(1 - 0.81) * options.effects.exposure_jitter * normal(rng);
    return 1.0 + exposure_state;
  };
  std::vector<PlannedFrame> frames;
  if (!test_day) {
    const std::vector<double> xs = EvenPositions(0.5 * fw, area_w - 0.5 * fw, fw * (1 - options.overlap_along));
    const std::vector<double> ys = EvenPositions(0.5 * fh, area_h - 0.5 * fh, fh * (1 - options.overlap_across));
    double distance = 0;
    Eigen::Vector2d last(xs.front(), ys.front());
    for (size_t row = 0; row < ys.size(); ++row) {
      const bool forward = row % 2 == 0;
      for (size_t k = 0; k < xs.size(); ++k) {
        const double x = forward ? xs[k] : xs[xs.size() - 1 - k];
        Eigen::Vector2d c(x + options.position_jitter_mm * normal(rng),
                          ys[row] + options.position_jitter_mm * normal(rng));
        distance += (c - last).norm();
        last = c;
        // A return sweep driven backwards keeps the heading of the sweep before.
        const bool backwards = !forward && static_cast<int>(row / 2) < options.faults.backwards_sweeps;
        const double heading = (forward || backwards ? 0.0 : M_PI) + heading_sigma * normal(rng);
        const double scale = 1.0 + options.height_jitter * normal(rng);
        frames.push_back(MakeFrame(options, c, heading, scale,
                                   Eigen::Vector2d(forward ? 1.0 : -1.0, 0.0), distance,
                                   next_exposure()));
      }
    }
    return frames;
  }
  // Test day: straight runs between random waypoints, crossing the sweeps, any heading.
  const double margin = 0.5 * std::max(fw, fh);
  auto random_point = [&]() {
    const double lo_x = std::min(margin, 0.5 * area_w), hi_x = std::max(area_w - margin, 0.5 * area_w);
    const double lo_y = std::min(margin, 0.5 * area_h), hi_y = std::max(area_h - margin, 0.5 * area_h);
    return Eigen::Vector2d(lo_x + (hi_x - lo_x) * uniform(rng), lo_y + (hi_y - lo_y) * uniform(rng));
  };
  Eigen::Vector2d at = random_point();
  double distance = 0;
  double heading_offset = 2 * M_PI * uniform(rng);
  std::vector<int> run_of_frame;  // index of the straight run of each frame
  int run = 0;
  while (static_cast<int>(frames.size()) < options.test.frames) {
    const Eigen::Vector2d to = random_point();
    const Eigen::Vector2d d = to - at;
    const double len = d.norm();
    if (len < options.test.step_mm) continue;
    const Eigen::Vector2d dir = d / len;
    // The robot turns to a new, arbitrary heading relative to its motion at each waypoint.
    heading_offset = 2 * M_PI * uniform(rng);
    const double travel = std::atan2(dir.y(), dir.x());
    for (double s = 0; s < len && static_cast<int>(frames.size()) < options.test.frames;
         s += options.test.step_mm) {
      const Eigen::Vector2d c = at + s * dir;
      const double heading = travel + heading_offset + heading_sigma * normal(rng);
      const double scale = 1.0 + options.height_jitter * normal(rng);
      frames.push_back(MakeFrame(options, c, heading, scale, dir, distance + s, next_exposure()));
      run_of_frame.push_back(run);
    }
    distance += len;
    at = to;
    ++run;
  }
  if (options.test.hard.Any()) PlanHardDay(options, run_of_frame, &frames);
  return frames;
}

FrameConditions RecordedConditions(const SynthOptions& options, const PlannedFrame& frame) {
  FrameConditions c;
  if (!frame.has_hard_day) return c;
  const HardDayFrame& h = frame.hard;
  const double nan = FrameConditions::kUnknown;
  constexpr double kDeg = 180.0 / M_PI;
  c.tilt_deg = h.tilt * kDeg;
  c.tilt_dir_deg = h.tilt > 0 ? h.tilt_dir * kDeg : nan;
  c.light = h.light;
  c.light_x = h.light > 0 ? h.light_centre_px.x() : nan;
  c.light_y = h.light > 0 ? h.light_centre_px.y() : nan;
  c.sun = h.sun;
  c.sun_dir_deg = h.sun > 0 ? h.sun_dir * kDeg : nan;
  c.shadow = h.shadow;
  c.gain = h.gain;
  c.gamma = h.gamma;
  c.noise_sigma = h.noise_sigma >= 0 ? h.noise_sigma : (options.effects.noise ? options.effects.read_noise : 0.0);
  c.motion_blur_px = h.motion_blur_px;
  c.defocus_px = h.defocus_px;
  c.jpeg_quality = h.jpeg_quality;
  c.occluder_fraction = 0.0;  // measured by RenderFrame when the frame has occluders
  return c;
}

namespace {

// Ideal (undistorted) pixel of every observed pixel, cached per camera.
std::shared_ptr<const cv::Mat> UndistortionMap(const CameraModel& camera) {
  static std::mutex mutex;
  static std::map<std::vector<double>, std::shared_ptr<const cv::Mat>> cache;
  const std::vector<double> key = {double(camera.width), double(camera.height), camera.fx, camera.fy,
                                   camera.cx, camera.cy, camera.k1, camera.k2, camera.p1, camera.p2,
                                   camera.k3};
  std::lock_guard<std::mutex> lock(mutex);
  auto it = cache.find(key);
  if (it != cache.end()) return it->second;
  auto map = std::make_shared<cv::Mat>(camera.height, camera.width, CV_32FC2);
  for (int y = 0; y < camera.height; ++y) {
    for (int x = 0; x < camera.width; ++x) {
      const Eigen::Vector2d p = camera.Undistort(Eigen::Vector2d(x, y));
      map->at<cv::Vec2f>(y, x) = cv::Vec2f(static_cast<float>(p.x()), static_cast<float>(p.y()));
    }
  }
  if (cache.size() > 8) cache.clear();
  cache[key] = map;
  return map;
}

// The camera's view of the ground: ground mm of an ideal frame pixel. A level camera is the
// similarity map_from_frame (times mm_per_px); a tilted one is ray cast: the ray of ideal pixel
// p in the camera, ((p - c) / f, 1), turned by the tilt about the optical centre, meets the
// ground H = camera_height_mm * scale below it; offsets from where the centre ray meets it are
// turned by the heading and placed at the truth centre.
class FrameView {
 public:
  FrameView(const SynthOptions& options, const CameraModel& camera, const PlannedFrame& frame)
      : camera_(camera), heading_(Rigid2(frame.map_from_frame.theta, 0, 0).R()) {
    tilted_ = frame.has_hard_day && frame.hard.tilt > 0;
    const Eigen::Matrix2d rotation = heading_;
    a_ = options.mm_per_px * frame.map_from_frame.scale * rotation;
    b_ = options.mm_per_px * frame.map_from_frame.t;
    if (!tilted_) return;
    const double psi = frame.hard.tilt_dir;
    tilt_ = Eigen::AngleAxisd(frame.hard.tilt, Eigen::Vector3d(-std::sin(psi), std::cos(psi), 0)).toRotationMatrix();
    height_mm_ = options.camera_height_mm * frame.map_from_frame.scale;
    const Eigen::Vector2d c(camera.cx, camera.cy);
    centre_mm_ = a_ * c + b_;
    centre_offset_ = Level(c);
  }
  bool tilted() const { return tilted_; }
  const Eigen::Matrix2d& a() const { return a_; }
  const Eigen::Vector2d& b() const { return b_; }
  Eigen::Vector2d operator()(const Eigen::Vector2d& ideal) const {
    if (!tilted_) return a_ * ideal + b_;
    return centre_mm_ + heading_ * (Level(ideal) - centre_offset_);
  }

 private:
  // Where the ray of an ideal pixel meets the ground, mm, in the level camera's axes.
  Eigen::Vector2d Level(const Eigen::Vector2d& p) const {
    const Eigen::Vector3d ray = tilt_ * Eigen::Vector3d((p.x() - camera_.cx) / camera_.fx,
                                                        (p.y() - camera_.cy) / camera_.fy, 1.0);
    return (height_mm_ / ray.z()) * ray.head<2>();
  }

  const CameraModel& camera_;
  Eigen::Matrix2d heading_;
  bool tilted_ = false;
  Eigen::Matrix2d a_;
  Eigen::Vector2d b_;
  Eigen::Matrix3d tilt_ = Eigen::Matrix3d::Identity();
  double height_mm_ = 0;
  Eigen::Vector2d centre_mm_ = Eigen::Vector2d::Zero(), centre_offset_ = Eigen::Vector2d::Zero();
};

// Disc (pillbox) kernel of a defocused lens, each cell weighted by its covered area.
cv::Mat DiscKernel(double radius_px) {
  const int half = static_cast<int>(std::ceil(radius_px));
  cv::Mat k = cv::Mat::zeros(2 * half + 1, 2 * half + 1, CV_32F);
  constexpr int kSub = 8;
  for (int y = -half; y <= half; ++y)
    for (int x = -half; x <= half; ++x) {
      int inside = 0;
      for (int j = 0; j < kSub; ++j)
        for (int i = 0; i < kSub; ++i) {
          const double sx = x - 0.5 + (i + 0.5) / kSub, sy = y - 0.5 + (j + 0.5) / kSub;
          inside += sx * sx + sy * sy <= radius_px * radius_px;
        }
      k.at<float>(y + half, x + half) = static_cast<float>(inside);
    }
  return k / cv::sum(k)[0];
}

// Per-frame dirt and leaves drawn in image space until they cover the target fraction:
// premultiplied albedo and coverage images (covered pixels: alpha >= 0.5).
struct ImageOccluders {
  cv::Mat premultiplied, alpha;  // CV_32F
  double fraction = 0.0;
};

ImageOccluders DrawOccluders(int width, int height, double target, uint64_t seed) {
  ImageOccluders o;
  o.premultiplied = cv::Mat::zeros(height, width, CV_32F);
  o.alpha = cv::Mat::zeros(height, width, CV_32F);
  CellRng rng(seed);
  const double side = std::min(width, height);
  const double total = double(width) * height;
  constexpr int kShift = 4;  // fillPoly sub-pixel bits
  size_t covered = 0;
  for (int shape = 0; shape < 400 && covered < target * total; ++shape) {
    const bool leaf = rng.Bernoulli(0.55);
    const Eigen::Vector2d centre(rng.Uniform(-0.1, 1.1) * width, rng.Uniform(-0.1, 1.1) * height);
    const double angle = rng.Uniform(0, 2 * M_PI);
    const double ca = std::cos(angle), sa = std::sin(angle);
    std::vector<cv::Point> poly;
    double tone, grain;
    if (leaf) {
      const double len = side * rng.Uniform(0.15, 0.35);
      const double wid = len * kLeafWidthRatio * rng.Uniform(0.8, 1.2);
      for (int side_sign : {1, -1})
        for (int k = 0; k <= 24; ++k) {
          const double u = side_sign > 0 ? -1.0 + k / 12.0 : 1.0 - k / 12.0;
          const double v = side_sign * 0.5 * wid * std::pow(std::max(0.0, 1.0 - u * u), kLeafShapeExponent);
          const double x = 0.5 * len * u, y = v;
          poly.emplace_back(cv::Point(static_cast<int>(std::lround((centre.x() + ca * x - sa * y) * (1 << kShift))),
                                      static_cast<int>(std::lround((centre.y() + sa * x + ca * y) * (1 << kShift)))));
        }
      tone = rng.Uniform(0.18, 0.55);
      grain = 0.1;
    } else {
      const double radius = side * rng.Uniform(0.04, 0.12);
      const double p1 = rng.Uniform(0, 2 * M_PI), p2 = rng.Uniform(0, 2 * M_PI), p3 = rng.Uniform(0, 2 * M_PI);
      for (int k = 0; k < 36; ++k) {
        const double phi = 2 * M_PI * k / 36;
        const double r = radius * (1 + 0.2 * std::sin(2 * phi + p1) + 0.12 * std::sin(3 * phi + p2) +
                                   0.08 * std::sin(5 * phi + p3));
        poly.emplace_back(cv::Point(static_cast<int>(std::lround((centre.x() + r * std::cos(phi)) * (1 << kShift))),
                                    static_cast<int>(std::lround((centre.y() + r * std::sin(phi)) * (1 << kShift)))));
      }
      tone = rng.Bernoulli(0.7) ? rng.Uniform(0.06, 0.25) : rng.Uniform(0.6, 0.85);  // mud or dust
      grain = 0.2;
    }
    const uint64_t grain_seed = rng.NextU64();
    cv::Rect box = cv::boundingRect(poly);
    box = cv::Rect(box.x >> kShift, box.y >> kShift, (box.width >> kShift) + 3, (box.height >> kShift) + 3) &
          cv::Rect(0, 0, width, height);
    if (box.area() == 0) continue;
    cv::Mat mask = cv::Mat::zeros(box.size(), CV_8U);
    std::vector<cv::Point> local;
    for (const cv::Point& p : poly) local.emplace_back(p.x - (box.x << kShift), p.y - (box.y << kShift));
    cv::fillPoly(mask, std::vector<std::vector<cv::Point>>{local}, cv::Scalar(255), cv::LINE_AA, kShift);
    for (int y = 0; y < box.height; ++y) {
      const uchar* m = mask.ptr<uchar>(y);
      float* pa = o.alpha.ptr<float>(box.y + y) + box.x;
      float* pp = o.premultiplied.ptr<float>(box.y + y) + box.x;
      for (int x = 0; x < box.width; ++x) {
        if (!m[x]) continue;
        const float a = m[x] / 255.0f;
        const double t = tone * (1.0 - grain + grain * ValueNoise((box.x + x) / 3.0, (box.y + y) / 3.0, grain_seed));
        const bool was = pa[x] >= 0.5f;
        pp[x] = static_cast<float>(a * t + (1 - a) * pp[x]);
        pa[x] = a + (1 - a) * pa[x];
        covered += (pa[x] >= 0.5f) && !was;
      }
    }
  }
  o.fraction = covered / total;
  return o;
}

// Light falling on the frame (hard day): cart light, sun ramp and shadow, per observed pixel.
class FrameLight {
 public:
  FrameLight(const HardDayFrame& h, int width, int height) : h_(h) {
    active_ = h.light > 0 || h.sun > 0 || h.shadow > 0;
    double far2 = 0;
    for (double x : {0.0, width - 1.0})
      for (double y : {0.0, height - 1.0}) far2 = std::max(far2, (Eigen::Vector2d(x, y) - h.light_centre_px).squaredNorm());
    inv_far2_ = 1.0 / std::max(far2, 1.0);
    sun_u_ = Eigen::Vector2d(std::cos(h.sun_dir), std::sin(h.sun_dir));
    double lo = 1e300, hi = -1e300;
    for (double x : {0.0, width - 1.0})
      for (double y : {0.0, height - 1.0}) {
        const double d = sun_u_.dot(Eigen::Vector2d(x, y));
        lo = std::min(lo, d);
        hi = std::max(hi, d);
      }
    sun_lo_ = lo;
    sun_inv_span_ = 1.0 / std::max(hi - lo, 1.0);
    shadow_u_ = Eigen::Vector2d(std::cos(h.shadow_angle), std::sin(h.shadow_angle));
  }
  bool active() const { return active_; }
  double Factor(double x, double y) const {
    const Eigen::Vector2d p(x, y);
    double f = 1.0;
    if (h_.light > 0) f *= 1.0 - h_.light * (p - h_.light_centre_px).squaredNorm() * inv_far2_;
    if (h_.sun > 0) f *= 1.0 + h_.sun * ((sun_u_.dot(p) - sun_lo_) * sun_inv_span_ - 0.5);
    if (h_.shadow > 0) {
      const Eigen::Vector2d d = p - h_.shadow_point;
      double signed_px;  // > 0 outside the shadow
      if (h_.shadow_blob) {
        const double u = shadow_u_.dot(d), v = shadow_u_.x() * d.y() - shadow_u_.y() * d.x();
        const double rho = std::hypot(u / h_.shadow_radii.x(), v / h_.shadow_radii.y());
        signed_px = (rho - 1.0) * std::sqrt(h_.shadow_radii.x() * h_.shadow_radii.y());
      } else {
        signed_px = shadow_u_.dot(d);
      }
      const double half = 0.5 * h_.shadow_edge_px;
      f *= 1.0 - h_.shadow * (1.0 - Smoothstep(-half, half, signed_px));
    }
    return f;
  }

 private:
  const HardDayFrame& h_;
  bool active_ = false;
  double inv_far2_ = 1.0;
  Eigen::Vector2d sun_u_, shadow_u_;
  double sun_lo_ = 0, sun_inv_span_ = 1;
};

// The sweep faults of a database session: drops the gaps' frames from the plan and returns
// which of the remaining frames are blank.
std::vector<bool> ApplySweepFaults(const SynthOptions& options, std::vector<PlannedFrame>* plan) {
  const SweepFaultsOptions& f = options.faults;
  std::mt19937_64 rng(SubSeed(options.seed, kFaultLayer + 1));
  const int n = static_cast<int>(plan->size());
  std::vector<bool> drop(plan->size(), false);
  for (int g = 0; g < f.gaps && n >= f.gap_frames + 2; ++g) {
    std::uniform_int_distribution<int> start(1, n - 1 - f.gap_frames);
    const int first = start(rng);
    for (int k = first; k < first + f.gap_frames; ++k) drop[k] = true;
  }
  std::vector<PlannedFrame> kept;
  for (int k = 0; k < n; ++k)
    if (!drop[k]) kept.push_back((*plan)[k]);
  *plan = std::move(kept);
  std::vector<int> order(plan->size());
  for (size_t k = 0; k < order.size(); ++k) order[k] = static_cast<int>(k);
  std::shuffle(order.begin(), order.end(), rng);
  std::vector<bool> blank(plan->size(), false);
  for (int k = 0; k < std::min<int>(f.blank_frames, static_cast<int>(order.size())); ++k) blank[order[k]] = true;
  return blank;
}

}  // namespace

Eigen::Vector2d GroundOfPixel(const SynthOptions& options, const CameraModel& camera,
                              const PlannedFrame& frame, const Eigen::Vector2d& ideal_px) {
  return FrameView(options, camera, frame)(ideal_px);
}

cv::Mat RenderFrame(const SynthGround& ground, const CameraModel& camera,
                    const SynthOptions& options, bool test_day, const PlannedFrame& frame,
                    uint64_t frame_seed, double* occluded, FrameConditions* conditions) {
  const CameraEffectsOptions& fx = options.effects;
  const std::shared_ptr<const cv::Mat> ideal_map =
      camera.HasDistortion() ? UndistortionMap(camera) : nullptr;
  const bool hard = test_day && frame.has_hard_day;
  const HardDayFrame neutral;
  const HardDayFrame& hd = hard ? frame.hard : neutral;
  // mm on the ground = A * ideal_px + b (level camera), or ray cast (tilted camera).
  const FrameView view(options, camera, frame);
  const bool tilted = hard && view.tilted();
  const Eigen::Matrix2d rotation = Rigid2(frame.map_from_frame.theta, 0, 0).R();
  const Eigen::Matrix2d& a = view.a();
  const Eigen::Vector2d& b = view.b();
  const int n = options.supersample;
  std::vector<Eigen::Vector2d> offsets, sub_px;
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      sub_px.emplace_back((i + 0.5) / n - 0.5, (j + 0.5) / n - 0.5);
      offsets.push_back(a * sub_px.back());
    }
  const double inv_samples = 1.0 / offsets.size();
  double gain = ground.exposure_gain() * frame.exposure * (test_day ? options.test.exposure : 1.0);
  double gamma = test_day ? options.test.gamma : 1.0;
  if (hard) {
    gain *= hd.gain;
    gamma *= hd.gamma;
  }
  const double half_diag2 = 0.25 * (double(camera.width) * camera.width + double(camera.height) * camera.height);
  const FrameLight light(hd, camera.width, camera.height);
  const ImageOccluders occluders = hd.occluder_target > 0
                                       ? DrawOccluders(camera.width, camera.height, hd.occluder_target, hd.occluder_seed)
                                       : ImageOccluders();
  const bool has_occluders = !occluders.alpha.empty();

  // The ground under the frame (its footprint, with a margin for distortion and subsamples).
  double x0 = 1e300, y0 = 1e300, x1 = -1e300, y1 = -1e300;
  for (double cx : {-0.1 * camera.width, 1.1 * camera.width})
    for (double cy : {-0.1 * camera.height, 1.1 * camera.height}) {
      const Eigen::Vector2d w = tilted ? view(Eigen::Vector2d(cx, cy)) : Eigen::Vector2d(a * Eigen::Vector2d(cx, cy) + b);
      x0 = std::min(x0, w.x());
      y0 = std::min(y0, w.y());
      x1 = std::max(x1, w.x());
      y1 = std::max(y1, w.y());
    }
  const SynthGround::Region region(ground, x0, y0, x1, y1);

  cv::Mat image(camera.height, camera.width, CV_32F);
  size_t covered = 0;
  for (int y = 0; y < camera.height; ++y) {
    float* row = image.ptr<float>(y);
    const float* occ_alpha = has_occluders ? occluders.alpha.ptr<float>(y) : nullptr;
    const float* occ_tone = has_occluders ? occluders.premultiplied.ptr<float>(y) : nullptr;
    for (int x = 0; x < camera.width; ++x) {
      Eigen::Vector2d ideal(x, y);
      if (ideal_map) {
        const cv::Vec2f m = ideal_map->at<cv::Vec2f>(y, x);
        ideal = Eigen::Vector2d(m[0], m[1]);
      }
      double sum = 0;
      bool any_leaf = false;
      if (!tilted) {
        const Eigen::Vector2d base = a * ideal + b;
        for (const Eigen::Vector2d& o : offsets) {
          bool leaf = false;
          sum += region.Albedo(base.x() + o.x(), base.y() + o.y(), &leaf);
          any_leaf |= leaf;
        }
      } else {
        for (const Eigen::Vector2d& o : sub_px) {
          bool leaf = false;
          const Eigen::Vector2d g = view(ideal + o);
          sum += region.Albedo(g.x(), g.y(), &leaf);
          any_leaf |= leaf;
        }
      }
      double albedo = sum * inv_samples;
      if (has_occluders) {
        albedo = occ_tone[x] + (1.0 - occ_alpha[x]) * albedo;
        any_leaf |= occ_alpha[x] >= 0.5f;
      }
      covered += any_leaf;
      double v = has_occluders ? albedo * gain : sum * inv_samples * gain;
      if (fx.vignetting) {
        const double dx = x - camera.cx, dy = y - camera.cy;
        const double r2 = (dx * dx + dy * dy) / half_diag2;
        v *= 1.0 - fx.vignetting_strength * (0.7 * r2 + 0.3 * r2 * r2);
      }
      if (light.active()) v *= light.Factor(x, y);
      v = std::pow(std::clamp(v, 0.0, 1.0), gamma);
      row[x] = static_cast<float>(255.0 * v);
    }
  }
  if (hd.motion_blur_px > 0.05 || (hd.motion_blur_px <= 0 && fx.motion_blur && fx.motion_blur_px > 0.05)) {
    const double length = hd.motion_blur_px > 0 ? hd.motion_blur_px : fx.motion_blur_px;
    const Eigen::Vector2d dir = rotation.transpose() * frame.motion_in_map;
    cv::filter2D(image, image, -1, LineBlurKernel(dir, length), cv::Point(-1, -1), 0,
                 cv::BORDER_REFLECT);
  }
  if (hd.defocus_px > 0) {
    cv::filter2D(image, image, -1, DiscKernel(hd.defocus_px), cv::Point(-1, -1), 0, cv::BORDER_REFLECT);
  } else if (fx.defocus && fx.defocus_sigma_px > 0.05) {
    cv::GaussianBlur(image, image, cv::Size(0, 0), fx.defocus_sigma_px, 0, cv::BORDER_REFLECT);
  }
  cv::Mat out(camera.height, camera.width, CV_8U);
  std::mt19937_64 rng(frame_seed);
  std::normal_distribution<float> normal(0.0f, 1.0f);
  const bool frame_noise = hd.noise_sigma >= 0;
  const double read_noise = frame_noise ? hd.noise_sigma : fx.read_noise;
  const double shot_noise = fx.noise ? fx.shot_noise : 0.0;
  for (int y = 0; y < camera.height; ++y) {
    const float* in = image.ptr<float>(y);
    uchar* o = out.ptr<uchar>(y);
    for (int x = 0; x < camera.width; ++x) {
      float v = in[x];
      if (fx.noise || frame_noise) {
        const float sigma = static_cast<float>(std::sqrt(
            read_noise * read_noise + shot_noise * shot_noise * std::max(0.0f, v) / 255.0));
        v += sigma * normal(rng);
      }
      o[x] = static_cast<uchar>(std::clamp(std::lround(v), 0L, 255L));
    }
  }
  if (hd.jpeg_quality > 0) {
    std::vector<uchar> bytes;
    cv::imencode(".jpg", out, bytes, {cv::IMWRITE_JPEG_QUALITY, hd.jpeg_quality});
    out = cv::imdecode(bytes, cv::IMREAD_GRAYSCALE);
  }
  if (occluded) *occluded = static_cast<double>(covered) / (double(camera.width) * camera.height);
  if (conditions) {
    *conditions = RecordedConditions(options, frame);
    if (hard) conditions->occluder_fraction = occluders.fraction;
  }
  return out;
}

Capture GenerateCapture(const SynthOptions& options, const std::string& out_dir,
                        const ProgressCallback& progress) {
  if (!options.Check()) throw UsageError("synth: invalid options (see message above)");
  const bool test_day = options.session == "test";
  std::vector<PlannedFrame> plan = PlanSession(options);
  const std::vector<bool> blank = ApplySweepFaults(options, &plan);
  const SynthGround ground(options, test_day);
  Capture capture;
  capture.dir = out_dir;
  capture.info.texture = options.photo.empty() ? options.texture : "photo";
  capture.info.name = capture.info.texture + "-" + options.session;
  capture.info.session = options.session;
  capture.info.truth_source = "synthetic";
  capture.info.camera = SynthCamera(options);
  capture.frames.resize(plan.size());
  const uint64_t noise_seed = SubSeed(options.seed, kNoiseLayer + (test_day ? 1000 : 0));
  std::atomic<size_t> done{0};
  ParallelFor(plan.size(), options.threads, [&](size_t i) {
    double occluded = 0;
    FrameConditions conditions;
    cv::Mat image;
    if (blank[i]) {
      // An overexposed or covered lens: flat grey and sensor noise.
      image = cv::Mat(capture.info.camera.height, capture.info.camera.width, CV_8U);
      cv::RNG rng(HashCell(static_cast<int64_t>(i), noise_seed));
      rng.fill(image, cv::RNG::NORMAL, 200, 2);
    } else {
      image = RenderFrame(ground, capture.info.camera, options, test_day, plan[i],
                          HashCell(static_cast<int64_t>(i), noise_seed), &occluded, &conditions);
    }
    char name[64];
    std::snprintf(name, sizeof(name), "frames/frame%06zu.%s", i, options.image_format.c_str());
    WriteImage((fs::path(out_dir) / name).string(), image);
    FrameRecord& f = capture.frames[i];
    f.index = static_cast<FrameId>(i);
    f.file = name;
    f.timestamp_us = plan[i].timestamp_us;
    f.has_truth = true;
    f.truth_map_from_frame = plan[i].map_from_frame.ToRigid();
    f.truth_scale = plan[i].map_from_frame.scale;
    f.occluded = test_day ? occluded : -1.0;
    if (test_day) f.conditions = conditions;
    const size_t d = ++done;
    if (progress) progress(d, plan.size());
  });
  WriteCapture(capture);
  return capture;
}

bool SynthStageOptions::Check() const {
  if (out.empty()) return OptionError("synth: the output folder is required");
  return synth.Check();
}

SynthStageSummary RunSynthStage(const SynthStageOptions& options, const StageProgress& progress) {
  if (!options.Check()) throw UsageError("synth: invalid options (see message above)");
  const auto start = std::chrono::steady_clock::now();
  RefuseOutputIsInput(options.out, {options.synth.photo}, "synth");
  if (HoldsCapture(options.out)) {
    if (!options.force)
      throw UsageError("synth: " + options.out + " already holds a capture (frames.csv); give --force to replace it, "
                       "or another --out");
    for (const std::string& f : CaptureIndexFiles(options.out))
      if (fs::is_regular_file(f)) fs::remove(f);
  }
  const Capture c = GenerateCapture(options.synth, options.out, progress.Loop("frames"));
  SynthStageSummary summary;
  summary.frames = c.frames.size();
  summary.width = c.info.camera.width;
  summary.height = c.info.camera.height;
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return summary;
}

}  // namespace mgps
