#include "datasets/synth.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <iostream>
#include <map>
#include <mutex>
#include <random>

#include <opencv2/imgproc.hpp>

#include "core/error.h"
#include "core/image_io.h"
#include "core/log.h"
#include "core/parallel.h"
#include "datasets/noise.h"

namespace mgps {
namespace fs = std::filesystem;

namespace {

constexpr uint64_t kPathLayer = 101;
constexpr uint64_t kTestPathLayer = 102;
constexpr uint64_t kWearLayer = 103;
constexpr uint64_t kLeafLayer = 104;
constexpr uint64_t kNoiseLayer = 105;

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

bool TestDayOptions::Check() const {
  if (frames < 1) return Fail("test day", "test-frames must be >= 1");
  if (!(step_mm > 0)) return Fail("test day", "test-step-mm must be positive");
  if (!(exposure > 0.05 && exposure < 5)) return Fail("test day", "test-exposure must be in (0.05, 5)");
  if (!(gamma > 0.2 && gamma < 5)) return Fail("test day", "test-gamma must be in (0.2, 5)");
  if (!(occluded_fraction >= 0 && occluded_fraction < 0.95))
    return Fail("test day", "occluded-fraction must be in [0, 0.95)");
  if (!(leaf_length_mm > 1)) return Fail("test day", "leaf-length-mm must be > 1");
  return !wear || wear_options.Check();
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
  return effects.Check() && test.Check();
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
        const double heading = (forward ? 0.0 : M_PI) + heading_sigma * normal(rng);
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
    }
    distance += len;
    at = to;
  }
  return frames;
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

cv::Mat MotionBlurKernel(const Eigen::Vector2d& direction_in_frame, double length_px) {
  const int half = static_cast<int>(std::ceil(0.5 * length_px)) + 1;
  cv::Mat k = cv::Mat::zeros(2 * half + 1, 2 * half + 1, CV_32F);
  const int samples = std::max(2, static_cast<int>(std::ceil(length_px * 4)));
  for (int i = 0; i < samples; ++i) {
    const double s = (static_cast<double>(i) / (samples - 1) - 0.5) * length_px;
    const double x = half + s * direction_in_frame.x(), y = half + s * direction_in_frame.y();
    const int x0 = static_cast<int>(std::floor(x)), y0 = static_cast<int>(std::floor(y));
    const double fx = x - x0, fy = y - y0;
    k.at<float>(y0, x0) += static_cast<float>((1 - fx) * (1 - fy));
    k.at<float>(y0, x0 + 1) += static_cast<float>(fx * (1 - fy));
    k.at<float>(y0 + 1, x0) += static_cast<float>((1 - fx) * fy);
    k.at<float>(y0 + 1, x0 + 1) += static_cast<float>(fx * fy);
  }
  return k / cv::sum(k)[0];
}

}  // namespace

cv::Mat RenderFrame(const SynthGround& ground, const CameraModel& camera,
                    const SynthOptions& options, bool test_day, const PlannedFrame& frame,
                    uint64_t frame_seed, double* occluded) {
  const CameraEffectsOptions& fx = options.effects;
  const std::shared_ptr<const cv::Mat> ideal_map =
      camera.HasDistortion() ? UndistortionMap(camera) : nullptr;
  // mm on the ground = A * ideal_px + b.
  const Eigen::Matrix2d rotation = Rigid2(frame.map_from_frame.theta, 0, 0).R();
  const Eigen::Matrix2d a = options.mm_per_px * frame.map_from_frame.scale * rotation;
  const Eigen::Vector2d b = options.mm_per_px * frame.map_from_frame.t;
  const int n = options.supersample;
  std::vector<Eigen::Vector2d> offsets;
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i)
      offsets.push_back(a * Eigen::Vector2d((i + 0.5) / n - 0.5, (j + 0.5) / n - 0.5));
  const double inv_samples = 1.0 / offsets.size();
  const double gain = ground.exposure_gain() * frame.exposure * (test_day ? options.test.exposure : 1.0);
  const double gamma = test_day ? options.test.gamma : 1.0;
  const double half_diag2 = 0.25 * (double(camera.width) * camera.width + double(camera.height) * camera.height);

  // The ground under the frame (its footprint, with a margin for distortion and subsamples).
  double x0 = 1e300, y0 = 1e300, x1 = -1e300, y1 = -1e300;
  for (double cx : {-0.1 * camera.width, 1.1 * camera.width})
    for (double cy : {-0.1 * camera.height, 1.1 * camera.height}) {
      const Eigen::Vector2d w = a * Eigen::Vector2d(cx, cy) + b;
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
    for (int x = 0; x < camera.width; ++x) {
      Eigen::Vector2d ideal(x, y);
      if (ideal_map) {
        const cv::Vec2f m = ideal_map->at<cv::Vec2f>(y, x);
        ideal = Eigen::Vector2d(m[0], m[1]);
      }
      const Eigen::Vector2d base = a * ideal + b;
      double sum = 0;
      bool any_leaf = false;
      for (const Eigen::Vector2d& o : offsets) {
        bool leaf = false;
        sum += region.Albedo(base.x() + o.x(), base.y() + o.y(), &leaf);
        any_leaf |= leaf;
      }
      covered += any_leaf;
      double v = sum * inv_samples * gain;
      if (fx.vignetting) {
        const double dx = x - camera.cx, dy = y - camera.cy;
        const double r2 = (dx * dx + dy * dy) / half_diag2;
        v *= 1.0 - fx.vignetting_strength * (0.7 * r2 + 0.3 * r2 * r2);
      }
      v = std::pow(std::clamp(v, 0.0, 1.0), gamma);
      row[x] = static_cast<float>(255.0 * v);
    }
  }
  if (fx.motion_blur && fx.motion_blur_px > 0.05) {
    const Eigen::Vector2d dir = rotation.transpose() * frame.motion_in_map;
    cv::filter2D(image, image, -1, MotionBlurKernel(dir, fx.motion_blur_px), cv::Point(-1, -1), 0,
                 cv::BORDER_REFLECT);
  }
  if (fx.defocus && fx.defocus_sigma_px > 0.05) {
    cv::GaussianBlur(image, image, cv::Size(0, 0), fx.defocus_sigma_px, 0, cv::BORDER_REFLECT);
  }
  cv::Mat out(camera.height, camera.width, CV_8U);
  std::mt19937_64 rng(frame_seed);
  std::normal_distribution<float> normal(0.0f, 1.0f);
  for (int y = 0; y < camera.height; ++y) {
    const float* in = image.ptr<float>(y);
    uchar* o = out.ptr<uchar>(y);
    for (int x = 0; x < camera.width; ++x) {
      float v = in[x];
      if (fx.noise) {
        const float sigma = static_cast<float>(std::sqrt(
            fx.read_noise * fx.read_noise + fx.shot_noise * fx.shot_noise * std::max(0.0f, v) / 255.0));
        v += sigma * normal(rng);
      }
      o[x] = static_cast<uchar>(std::clamp(std::lround(v), 0L, 255L));
    }
  }
  if (occluded) *occluded = static_cast<double>(covered) / (double(camera.width) * camera.height);
  return out;
}

Capture GenerateCapture(const SynthOptions& options, const std::string& out_dir,
                        const ProgressCallback& progress) {
  if (!options.Check()) throw UsageError("synth: invalid options (see message above)");
  const bool test_day = options.session == "test";
  const std::vector<PlannedFrame> plan = PlanSession(options);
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
    const cv::Mat image = RenderFrame(ground, capture.info.camera, options, test_day, plan[i],
                                      HashCell(static_cast<int64_t>(i), noise_seed), &occluded);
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
    const size_t d = ++done;
    if (progress) progress(d, plan.size());
  });
  WriteCapture(capture);
  return capture;
}

}  // namespace mgps
