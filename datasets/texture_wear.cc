// MakeWornTexture: new scratches and dirt drawn over a base texture (the test-day ground).
//
// Both kinds of wear are sparse objects in 64 mm cells, a Poisson number per cell, drawn from
// the wear seed alone; an object never reaches beyond the 3x3 cells around its own (scratches
// are at most 60 mm long, stains at most 30 mm across), so a point visits nine cells and rejects
// most objects with a bounding test before evaluating any noise.
#include <algorithm>
#include <cmath>
#include <iostream>
#include <stdexcept>

#include "datasets/noise.h"
#include "datasets/texture.h"

namespace mgps {
namespace {

constexpr double kWearCellMm = 64.0;
constexpr double kCellAreaM2 = kWearCellMm * kWearCellMm * 1e-6;
// Upper bound of both densities in WearOptions::Check (keeps the cells' Poisson means <= ~8).
constexpr double kMaxDensityPerM2 = 2000.0;
constexpr int kMaxObjectsPerCell = 48;
constexpr double kEdgeBlurMm = 0.08;

class WornTexture : public GroundTexture {
 public:
  WornTexture(std::unique_ptr<GroundTexture> base, const WearOptions& options)
      : base_(std::move(base)),
        scratch_mean_(options.scratches_per_m2 * kCellAreaM2),
        dirt_mean_(options.dirt_per_m2 * kCellAreaM2),
        scratch_seed_(SubSeed(options.seed, 101)),
        dirt_seed_(SubSeed(options.seed, 102)) {}

  float Albedo(double x_mm, double y_mm) const override {
    double albedo = base_->Albedo(x_mm, y_mm);
    const int64_t cx = static_cast<int64_t>(std::floor(x_mm / kWearCellMm));
    const int64_t cy = static_cast<int64_t>(std::floor(y_mm / kWearCellMm));
    for (int64_t j = cy - 1; j <= cy + 1; ++j) {
      for (int64_t i = cx - 1; i <= cx + 1; ++i) {
        if (dirt_mean_ > 0.0) albedo = Dirt(i, j, x_mm, y_mm, albedo);
      }
    }
    for (int64_t j = cy - 1; j <= cy + 1; ++j) {
      for (int64_t i = cx - 1; i <= cx + 1; ++i) {
        if (scratch_mean_ > 0.0) albedo = Scratches(i, j, x_mm, y_mm, albedo);
      }
    }
    return static_cast<float>(Clamp01(albedo));
  }

  bool Bounds(double* width_mm, double* height_mm) const override {
    return base_->Bounds(width_mm, height_mm);
  }

 private:
  // Soft dark blotches, 2-30 mm across, with a ragged outline and mottled inside.
  double Dirt(int64_t i, int64_t j, double x_mm, double y_mm, double albedo) const {
    const uint64_t cell = HashCell(i, j, dirt_seed_);
    CellRng rng(cell);
    const int count = PoissonFromUniform(dirt_mean_, rng.Uniform(), kMaxObjectsPerCell);
    for (int k = 0; k < count; ++k) {
      const double px = (static_cast<double>(i) + rng.Uniform()) * kWearCellMm;
      const double py = (static_cast<double>(j) + rng.Uniform()) * kWearCellMm;
      const double u = rng.Uniform();
      const double radius = 1.0 * std::pow(15.0, u);  // log-uniform 1..15 mm
      const double darkness = rng.Uniform(0.15, 0.5);
      const uint64_t shape_seed = rng.NextU64();
      const double dx = x_mm - px;
      const double dy = y_mm - py;
      const double d2 = dx * dx + dy * dy;
      const double reach = 1.35 * radius;
      if (d2 >= reach * reach) continue;
      const double inv = 2.0 / radius;
      const double ragged =
          radius * (1.0 + 0.3 * ValueNoise(dx * inv + 0.5, dy * inv + 0.5, shape_seed));
      const double mask = 1.0 - Smoothstep(0.35 * ragged, ragged, std::sqrt(d2));
      if (mask <= 0.0) continue;
      const double mottle = 0.75 + 0.25 * ValueNoise(x_mm * 1.2, y_mm * 1.2, shape_seed ^ 1);
      albedo *= 1.0 - darkness * mask * mottle;
    }
    return albedo;
  }

  // Thin bright or dark lines, 5-60 mm long, slightly bowed, tapering at both ends.
  double Scratches(int64_t i, int64_t j, double x_mm, double y_mm, double albedo) const {
    const uint64_t cell = HashCell(i, j, scratch_seed_);
    CellRng rng(cell);
    const int count = PoissonFromUniform(scratch_mean_, rng.Uniform(), kMaxObjectsPerCell);
    for (int k = 0; k < count; ++k) {
      const double sx = (static_cast<double>(i) + rng.Uniform()) * kWearCellMm;
      const double sy = (static_cast<double>(j) + rng.Uniform()) * kWearCellMm;
      const double angle = rng.Uniform(0.0, 6.283185307179586);
      const double length = 5.0 * std::pow(12.0, rng.Uniform());  // log-uniform 5..60 mm
      const double bow = length * rng.Uniform(-0.12, 0.12);         // sagitta of the bend
      const double half_width = rng.Uniform(0.05, 0.14);
      const bool bright = rng.Bernoulli(0.5);
      const double tone = bright ? rng.Uniform(0.8, 0.95) : rng.Uniform(0.03, 0.12);
      const double opacity = rng.Uniform(0.5, 0.9);
      const double ux = std::cos(angle);
      const double uy = std::sin(angle);
      const double rx = x_mm - sx;
      const double ry = y_mm - sy;
      const double t = rx * ux + ry * uy;
      if (t < -0.5 || t > length + 0.5) continue;
      const double n = -rx * uy + ry * ux;
      if (std::fabs(n) > std::fabs(bow) + 0.5) continue;
      const double s = t / length;
      const double offset = 4.0 * bow * s * (1.0 - s);
      const double taper = Smoothstep(0.0, 0.15, s) * Smoothstep(0.0, 0.15, 1.0 - s);
      const double w = half_width * (0.25 + 0.75 * taper);
      const double d = std::fabs(n - offset);
      const double coverage =
          (1.0 - Smoothstep(w - 0.5 * kEdgeBlurMm, w + 0.5 * kEdgeBlurMm, d)) * taper;
      albedo = Lerp(albedo, tone, opacity * coverage);
    }
    return albedo;
  }

  std::unique_ptr<GroundTexture> base_;
  double scratch_mean_;
  double dirt_mean_;
  uint64_t scratch_seed_;
  uint64_t dirt_seed_;
};

}  // namespace

bool WearOptions::Check() const {
  auto check_density = [](const char* field, double value) {
    if (std::isfinite(value) && value >= 0.0 && value <= kMaxDensityPerM2) return true;
    std::cerr << "WearOptions: " << field << " = " << value << " must be in [0, "
              << kMaxDensityPerM2 << "] per m^2\n";
    return false;
  };
  const bool scratches_ok = check_density("scratches_per_m2", scratches_per_m2);
  const bool dirt_ok = check_density("dirt_per_m2", dirt_per_m2);
  return scratches_ok && dirt_ok;
}

std::unique_ptr<GroundTexture> MakeWornTexture(std::unique_ptr<GroundTexture> base,
                                               const WearOptions& options) {
  if (base == nullptr) throw std::invalid_argument("MakeWornTexture: base texture is null");
  if (!options.Check()) throw std::invalid_argument("MakeWornTexture: invalid WearOptions");
  return std::make_unique<WornTexture>(std::move(base), options);
}

}  // namespace mgps
