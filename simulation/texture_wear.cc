// MakeWornTexture: new scratches and dirt drawn over a base texture (the test-day ground).
//
// Both kinds of wear are sparse objects in 64 mm cells, a Poisson number of each per cell,
// drawn from the wear seed alone. Objects are anchored at their centre and reach at most 32 mm
// from it (scratches are at most 60 mm long, stains at most 30 mm across), so a point only
// visits the 2x2 cells nearest to it; the common case, a cell without wear, costs one hash.
#include <algorithm>
#include <cmath>
#include <iostream>
#include <stdexcept>

#include "simulation/noise.h"
#include "simulation/texture.h"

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
        no_scratch_(std::exp(-scratch_mean_)),
        no_dirt_(std::exp(-dirt_mean_)),
        seed_(SubSeed(options.seed, 101)) {}

  float Albedo(double x_mm, double y_mm) const override {
    double albedo = base_->Albedo(x_mm, y_mm);
    int64_t x0 = 0;
    int64_t y0 = 0;
    NearestCellBlock(x_mm * (1.0 / kWearCellMm), y_mm * (1.0 / kWearCellMm), &x0, &y0);
    for (int64_t j = y0; j <= y0 + 1; ++j) {
      for (int64_t i = x0; i <= x0 + 1; ++i) {
        // The counts come straight from the cell hash; the objects' stream only when needed.
        const uint64_t h = HashCell(i, j, seed_);
        const double u_dirt = HighUnit(h);
        const double u_scratch = LowUnit(h);
        if (u_dirt <= no_dirt_ && u_scratch <= no_scratch_) continue;
        const int dirt = PoissonFromUniform(dirt_mean_, u_dirt, kMaxObjectsPerCell, no_dirt_);
        const int scratches = PoissonFromUniform(scratch_mean_, u_scratch, kMaxObjectsPerCell, no_scratch_);
        CellRng rng(h);
        for (int k = 0; k < dirt; ++k) albedo = Dirt(i, j, x_mm, y_mm, albedo, &rng);
        for (int k = 0; k < scratches; ++k) albedo = Scratch(i, j, x_mm, y_mm, albedo, &rng);
      }
    }
    return static_cast<float>(Clamp01(albedo));
  }

  bool Bounds(double* width_mm, double* height_mm) const override {
    return base_->Bounds(width_mm, height_mm);
  }

 private:
  // A soft dark blotch, 2-30 mm across, with a ragged outline and mottled inside. Every
  // object draws all its attributes before any early exit, so the stream stays in step.
  static double Dirt(int64_t i, int64_t j, double x_mm, double y_mm, double albedo, CellRng* rng) {
    const double px = (static_cast<double>(i) + rng->Uniform()) * kWearCellMm;
    const double py = (static_cast<double>(j) + rng->Uniform()) * kWearCellMm;
    const double radius = std::pow(15.0, rng->Uniform());  // log-uniform 1..15 mm
    const double darkness = rng->Uniform(0.15, 0.5);
    const uint64_t shape_seed = rng->NextU64();
    const double dx = x_mm - px;
    const double dy = y_mm - py;
    const double d2 = dx * dx + dy * dy;
    const double reach = 1.35 * radius;
    if (d2 >= reach * reach) return albedo;
    const double inv = 2.0 / radius;
    const double ragged =
        radius * (1.0 + 0.3 * GradientNoise(dx * inv + 0.5, dy * inv + 0.5, shape_seed));
    const double mask = 1.0 - Smoothstep(0.35 * ragged, ragged, std::sqrt(d2));
    if (mask <= 0.0) return albedo;
    const double mottle = 0.75 + 0.25 * GradientNoise(x_mm * 0.4, y_mm * 0.4, shape_seed ^ 1);
    return albedo * (1.0 - darkness * mask * mottle);
  }

  // A thin bright or dark line, 5-60 mm long, slightly bowed, tapering at both ends.
  static double Scratch(int64_t i, int64_t j, double x_mm, double y_mm, double albedo,
                        CellRng* rng) {
    const double mx = (static_cast<double>(i) + rng->Uniform()) * kWearCellMm;
    const double my = (static_cast<double>(j) + rng->Uniform()) * kWearCellMm;
    double ux = rng->Uniform(-1.0, 1.0);
    double uy = rng->Uniform(-1.0, 1.0);
    const double length = 5.0 * std::pow(12.0, rng->Uniform());  // log-uniform 5..60 mm
    const double bow = length * rng->Uniform(-0.1, 0.1);         // sagitta of the bend
    const double half_width = rng->Uniform(0.05, 0.14);
    const bool bright = rng->Bernoulli(0.5);
    const double tone = bright ? rng->Uniform(0.8, 0.95) : rng->Uniform(0.03, 0.12);
    const double opacity = rng->Uniform(0.5, 0.9);
    const double rx = x_mm - mx;
    const double ry = y_mm - my;
    // Cheap reject on the bounding circle before normalising the direction.
    const double reach = 0.5 * length + std::fabs(bow) + 0.5;
    if (rx * rx + ry * ry >= reach * reach) return albedo;
    const double norm = 1.0 / (std::sqrt(ux * ux + uy * uy) + 1e-9);
    ux *= norm;
    uy *= norm;
    const double t = rx * ux + ry * uy + 0.5 * length;  // 0 .. length along the chord
    if (t < 0.0 || t > length) return albedo;
    const double n = -rx * uy + ry * ux;
    const double s = t / length;
    const double offset = 4.0 * bow * s * (1.0 - s);
    const double taper = Smoothstep(0.0, 0.15, s) * Smoothstep(0.0, 0.15, 1.0 - s);
    const double w = half_width * (0.25 + 0.75 * taper);
    const double d = std::fabs(n - offset);
    const double coverage =
        (1.0 - Smoothstep(w - 0.5 * kEdgeBlurMm, w + 0.5 * kEdgeBlurMm, d)) * taper;
    return Lerp(albedo, tone, opacity * coverage);
  }

  std::unique_ptr<GroundTexture> base_;
  double scratch_mean_;
  double dirt_mean_;
  double no_scratch_;  // exp(-scratch_mean_): probability of a cell without scratches
  double no_dirt_;
  uint64_t seed_;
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
