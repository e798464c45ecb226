// The seven procedural ground families, their names and the factory.
//
// Conventions shared by the families: coordinates in mm; every random attribute comes from a
// CellRng seeded by the hash of the integer cell that owns the object; edges are smoothstep ramps
// about kEdgeBlurMm wide (one sample footprint); no noise lattice is finer than ~0.25 mm.
#include "datasets/texture.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include "datasets/noise.h"

namespace mgps {
namespace {

// Width of every anti-aliased edge (stone border, grout line, seam): one sample footprint of the
// 0.16 mm/px camera with 2x2 supersampling.
constexpr double kEdgeBlurMm = 0.08;

// A smooth periodic wave in [-1, 1] with period 1, cheaper than std::sin (a cubic-smoothed
// triangle wave); used for wood rings.
inline double Wave(double t) {
  const double f = t - std::floor(t);
  const double p = 4.0 * std::fabs(f - 0.5) - 1.0;
  return p * (1.5 - 0.5 * p * p);
}

// Anti-aliased coverage of a band of half-width `half_width_mm` around a line at signed
// distance `distance_mm`: 1 on the band, 0 off it.
inline double BandCoverage(double distance_mm, double half_width_mm) {
  const double d = std::fabs(distance_mm);
  return 1.0 - Smoothstep(half_width_mm - 0.5 * kEdgeBlurMm, half_width_mm + 0.5 * kEdgeBlurMm, d);
}

// ---------------------------------------------------------------------------------------------
// Asphalt (fine and coarse): crushed aggregate stones in bitumen binder.
//
// The stones are the regions of a jittered Voronoi diagram, each shrunk by its own binder gap
// and clipped by its own disc: Voronoi regions are convex polygons, so the stones get the
// straight faces and sharp corners of crushed rock (the disc rounds off some corners and makes
// the small stones), and the exact distance to the region border gives both the inset and the
// anti-aliased edge. Many stones are still coated with binder (little contrast), some regions
// hold no stone (binder pools or pits). The binder carries sand (value noise) and, for coarse
// asphalt, a layer of small chips between the big stones.
struct AsphaltParams {
  // Mean stone spacing (Voronoi cell size), mm.
  double cell_mm;
  // Range of the binder gap around each stone, mm.
  double gap_min_mm;
  double gap_max_mm;
  // Probability that a region has no stone, and that such a region is a dark pit.
  double empty_prob;
  double pit_prob;
  // Share of stones still coated with binder (tone only slightly above it).
  double coated_prob;
  // Tone range of clean stones and the share of bright (quartz-like) ones among them.
  double stone_lo;
  double stone_hi;
  double bright_prob;
  // Binder tone and the relative amplitude of its sand texture.
  double binder_tone;
  double sand_amplitude;
  // Small chips in the binder (0 cell size = none).
  double chip_cell_mm;
};

class AsphaltTexture : public GroundTexture {
 public:
  AsphaltTexture(const AsphaltParams& params, uint64_t seed)
      : p_(params),
        stone_seed_(SubSeed(seed, 1)),
        sand_seed_(SubSeed(seed, 2)),
        chip_seed_(SubSeed(seed, 3)),
        tone_seed_(SubSeed(seed, 4)) {}

  float Albedo(double x_mm, double y_mm) const override {
    const double inv_cell = 1.0 / p_.cell_mm;
    const VoronoiSample v = Voronoi(x_mm * inv_cell, y_mm * inv_cell, stone_seed_, 0.75);
    CellRng rng(v.cell_hash);
    const double gap = rng.Uniform(p_.gap_min_mm, p_.gap_max_mm);
    const double radius = rng.Uniform(0.4, 0.8) * p_.cell_mm;
    const double kind = rng.Uniform();
    const double sand = ValueNoise(x_mm * (1.0 / 0.3), y_mm * (1.0 / 0.3), sand_seed_);
    double binder = p_.binder_tone * (1.0 + p_.sand_amplitude * sand);
    const double edge_mm = v.edge * p_.cell_mm;
    // Rough outline: the border distance wobbles by a few percent of the stone size.
    const double rough =
        0.05 * p_.cell_mm * ValueNoise(x_mm * 4.0 * inv_cell, y_mm * 4.0 * inv_cell, tone_seed_);
    const double inside = std::min(edge_mm - gap, radius - v.f1 * p_.cell_mm) + rough;
    if (p_.chip_cell_mm > 0.0 && inside < 0.5 * kEdgeBlurMm) binder = Chips(x_mm, y_mm, binder);
    if (kind < p_.empty_prob) {
      if (kind > p_.empty_prob * p_.pit_prob) return static_cast<float>(Clamp01(binder));
      // A pit: darker than the binder, with a soft rim.
      const double depth = Smoothstep(0.0, 0.4 * p_.cell_mm, inside);
      return static_cast<float>(Clamp01(binder * (1.0 - 0.75 * depth)));
    }
    const double coverage = Smoothstep(-0.5 * kEdgeBlurMm, 0.5 * kEdgeBlurMm, inside);
    if (coverage <= 0.0) return static_cast<float>(Clamp01(binder));
    double tone = 0.0;
    if (kind < p_.empty_prob + p_.coated_prob) {
      tone = p_.binder_tone * rng.Uniform(1.1, 1.45);
    } else if (rng.Bernoulli(p_.bright_prob)) {
      tone = rng.Uniform(p_.stone_hi, std::min(1.0, p_.stone_hi + 0.2));
    } else {
      tone = rng.Uniform(p_.stone_lo, p_.stone_hi);
    }
    // Rounded rim, a tilt towards a per-stone light direction, and grain on the face.
    const double light_x = rng.Uniform(-1.0, 1.0);
    const double light_y = rng.Uniform(-1.0, 1.0);
    const double rim = 0.75 + 0.25 * Smoothstep(0.0, 0.3 * p_.cell_mm, inside);
    const double tilt = 1.0 + 0.15 * (light_x * v.dx + light_y * v.dy);
    tone *= rim * tilt * (1.0 + 0.06 * sand);
    return static_cast<float>(Clamp01(Lerp(binder, tone, coverage)));
  }

 private:
  // Small chips filling the binder between the big stones (coarse asphalt).
  double Chips(double x_mm, double y_mm, double binder) const {
    const double inv = 1.0 / p_.chip_cell_mm;
    const WorleySample c = Worley(x_mm * inv, y_mm * inv, chip_seed_, 0.65);
    CellRng rng(c.cell_hash);
    if (rng.Bernoulli(0.5)) return binder;
    const double radius = rng.Uniform(0.2, 0.45) * p_.chip_cell_mm;
    const double border = 0.5 * (c.f2 - c.f1) * p_.chip_cell_mm;
    const double inside = std::min(radius - c.f1 * p_.chip_cell_mm, border - 0.1);
    const double coverage = Smoothstep(-0.5 * kEdgeBlurMm, 0.5 * kEdgeBlurMm, inside);
    return Lerp(binder, binder * rng.Uniform(1.3, 2.5), coverage);
  }

  AsphaltParams p_;
  uint64_t stone_seed_;
  uint64_t sand_seed_;
  uint64_t chip_seed_;
  uint64_t tone_seed_;
};

AsphaltParams FineAsphaltParams() {
  AsphaltParams p;
  p.cell_mm = 2.8;
  p.gap_min_mm = 0.1;
  p.gap_max_mm = 0.45;
  p.empty_prob = 0.12;
  p.pit_prob = 0.3;
  p.coated_prob = 0.64;
  p.stone_lo = 0.26;
  p.stone_hi = 0.42;
  p.bright_prob = 0.12;
  p.binder_tone = 0.16;
  p.sand_amplitude = 0.25;
  p.chip_cell_mm = 0.0;
  return p;
}

AsphaltParams CoarseAsphaltParams() {
  AsphaltParams p;
  p.cell_mm = 8.0;
  p.gap_min_mm = 0.3;
  p.gap_max_mm = 1.5;
  p.empty_prob = 0.1;
  p.pit_prob = 0.3;
  p.coated_prob = 0.15;
  p.stone_lo = 0.4;
  p.stone_hi = 0.75;
  p.bright_prob = 0.2;
  p.binder_tone = 0.09;
  p.sand_amplitude = 0.4;
  p.chip_cell_mm = 1.6;
  return p;
}

// ---------------------------------------------------------------------------------------------
// Concrete: smooth light cement with large-scale mottling (fBm, 80 and 40 mm), fine sand (fBm at
// 0.8 and 0.3 mm plus sparse grains), air holes in two size classes and rare hairline cracks.
//
// Grains, pores and cracks each sit inside their own cell (placed so that they never leave it),
// so a point only checks its own cell of each layer.
class ConcreteTexture : public GroundTexture {
 public:
  explicit ConcreteTexture(uint64_t seed)
      : mottle_seed_(SubSeed(seed, 11)),
        sand_seed_(SubSeed(seed, 12)),
        grain_seed_(SubSeed(seed, 13)),
        pore_seed_(SubSeed(seed, 14)),
        hole_seed_(SubSeed(seed, 15)),
        crack_seed_(SubSeed(seed, 16)) {}

  float Albedo(double x_mm, double y_mm) const override {
    double tone = 0.63 + 0.1 * Fbm(x_mm * (1.0 / 80.0), y_mm * (1.0 / 80.0), mottle_seed_, 2);
    tone += 0.02 * Fbm(x_mm * (1.0 / 0.8), y_mm * (1.0 / 0.8), sand_seed_, 2, 2.6);
    tone += Disc(x_mm, y_mm, 0.8, grain_seed_, 0.35, 0.08, 0.25, 0.12);
    tone -= tone * Disc(x_mm, y_mm, 1.6, pore_seed_, 0.2, 0.1, 0.35, 0.55);
    tone -= tone * Disc(x_mm, y_mm, 7.0, hole_seed_, 0.25, 0.35, 1.0, 0.7);
    tone *= 1.0 - 0.45 * Crack(x_mm, y_mm);
    return static_cast<float>(Clamp01(tone));
  }

 private:
  // A disc of random radius in [r_min, r_max] mm in a `cell_mm` cell with probability `prob`.
  // Returns its signed amplitude (|amp| up to `amplitude`, sign random) times anti-aliased
  // coverage, with a soft profile so pores look like holes rather than stamps.
  static double Disc(double x_mm, double y_mm, double cell_mm, uint64_t seed, double prob,
                     double r_min, double r_max, double amplitude) {
    const double cx = std::floor(x_mm / cell_mm);
    const double cy = std::floor(y_mm / cell_mm);
    CellRng rng(HashCell(static_cast<int64_t>(cx), static_cast<int64_t>(cy), seed));
    if (!rng.Bernoulli(prob)) return 0.0;
    // Small discs are common, large ones rare.
    const double u = rng.Uniform();
    const double r = r_min + (r_max - r_min) * u * u;
    const double px = (cx + 0.0) * cell_mm + r + rng.Uniform() * (cell_mm - 2.0 * r);
    const double py = (cy + 0.0) * cell_mm + r + rng.Uniform() * (cell_mm - 2.0 * r);
    const double a = amplitude * rng.Uniform(0.5, 1.0);
    const double dx = x_mm - px;
    const double dy = y_mm - py;
    const double d2 = dx * dx + dy * dy;
    const double outer = r + 0.5 * kEdgeBlurMm;
    if (d2 >= outer * outer) return 0.0;
    const double d = std::sqrt(d2);
    const double coverage = 1.0 - Smoothstep(r - 0.5 * kEdgeBlurMm, outer, d);
    const double profile = 0.6 + 0.4 * (1.0 - d * d / (outer * outer));
    return a * coverage * profile;
  }

  // Coverage in [0, 1] of hairline cracks: wobbly segments of 80-300 mm, at most one per
  // 400 mm cell and kept inside it (with room for the wobble), so only the own cell is visited.
  double Crack(double x_mm, double y_mm) const {
    constexpr double kCell = 400.0;
    const double fx = std::floor(x_mm / kCell);
    const double fy = std::floor(y_mm / kCell);
    const uint64_t h = HashCell(static_cast<int64_t>(fx), static_cast<int64_t>(fy), crack_seed_);
    CellRng rng(h);
    if (!rng.Bernoulli(0.3)) return 0.0;
    const double length = rng.Uniform(80.0, 300.0);
    const double margin = 0.5 * length + 6.0;
    const double mx = fx * kCell + rng.Uniform(margin, kCell - margin);
    const double my = fy * kCell + rng.Uniform(margin, kCell - margin);
    // Direction from a random point on the unit circle's square (normalised), no trigonometry.
    double ux = rng.Uniform(-1.0, 1.0);
    double uy = rng.Uniform(-1.0, 1.0);
    const double norm = std::sqrt(ux * ux + uy * uy) + 1e-12;
    ux /= norm;
    uy /= norm;
    const double half_width = rng.Uniform(0.06, 0.12);
    const double rx = x_mm - mx;
    const double ry = y_mm - my;
    const double t = rx * ux + ry * uy + 0.5 * length;  // 0 .. length along the crack
    if (t < 0.0 || t > length) return 0.0;
    const double n = -rx * uy + ry * ux;
    if (std::fabs(n) > 5.0) return 0.0;
    // Wobble perpendicular to the crack, taper at both ends.
    const double wobble = 3.0 * ValueNoise1(t * (1.0 / 15.0), h) +
                          0.6 * ValueNoise1(t * (1.0 / 2.5) + 100.0, h);
    const double taper = Smoothstep(0.0, 10.0, t) * Smoothstep(0.0, 10.0, length - t);
    return BandCoverage(n - wobble, half_width * (0.3 + 0.7 * taper)) * taper;
  }

  uint64_t mottle_seed_;
  uint64_t sand_seed_;
  uint64_t grain_seed_;
  uint64_t pore_seed_;
  uint64_t hole_seed_;
  uint64_t crack_seed_;
};

// ---------------------------------------------------------------------------------------------
// Granite tiles: polished crystal speckle on 300 mm tiles with 2.5 mm grout seams.
//
// Crystals are the cells of a 1.5 mm Worley pattern. A crystal is black (mica, hornblende) where
// a 4 mm gradient-noise field, read at the crystal's site, is high, so dark crystals gather into
// irregular grains of one to a few crystals (1-4 mm), as in real salt-and-pepper granite; the
// others are white feldspar or gray quartz. Crystal borders are anti-aliased by blending with
// the second-nearest crystal's tone. Each tile seeds its own crystals, so the pattern breaks at
// the seams as cut stone does.
class GraniteTexture : public GroundTexture {
 public:
  explicit GraniteTexture(uint64_t seed)
      : tile_seed_(SubSeed(seed, 21)), gloss_seed_(SubSeed(seed, 22)) {}

  float Albedo(double x_mm, double y_mm) const override {
    constexpr double kTile = 300.0;
    constexpr double kHalfGrout = 1.25;
    const double tx = std::floor(x_mm / kTile);
    const double ty = std::floor(y_mm / kTile);
    const double lx = x_mm - tx * kTile;
    const double ly = y_mm - ty * kTile;
    // Distance to the nearest seam (seams on the tile borders).
    const double seam = std::min(std::min(lx, kTile - lx), std::min(ly, kTile - ly));
    const double grout_cov = 1.0 - Smoothstep(kHalfGrout - 0.5 * kEdgeBlurMm,
                                              kHalfGrout + 0.5 * kEdgeBlurMm, seam);
    const double grout = 0.4 + 0.04 * ValueNoise(x_mm * 2.0, y_mm * 2.0, gloss_seed_);
    if (grout_cov >= 1.0) return static_cast<float>(grout);
    const uint64_t crystal_seed =
        HashCell(static_cast<int64_t>(tx), static_cast<int64_t>(ty), tile_seed_);

    constexpr double kCell = 1.5;
    const double gx = lx * (1.0 / kCell);
    const double gy = ly * (1.0 / kCell);
    const WorleySample w = Worley(gx, gy, crystal_seed, 0.65);
    const double own = CrystalTone(w.cell_hash, gx - w.dx, gy - w.dy, crystal_seed);
    const double other = CrystalTone(w.second_hash, gx - w.dx2, gy - w.dy2, crystal_seed);
    const double border_mm = 0.5 * (w.f2 - w.f1) * kCell;
    const double blend = 0.5 + 0.5 * Smoothstep(0.0, 0.5 * kEdgeBlurMm, border_mm);
    double tone = Lerp(other, own, blend);
    // Polish: slow sheen variation across the tile.
    tone *= 1.0 + 0.04 * ValueNoise(x_mm * (1.0 / 60.0), y_mm * (1.0 / 60.0), gloss_seed_);
    return static_cast<float>(Clamp01(Lerp(tone, grout, grout_cov)));
  }

 private:
  // Tone of the crystal with site (sx, sy) in lattice units.
  static double CrystalTone(uint64_t cell_hash, double sx, double sy, uint64_t tile_seed) {
    CellRng rng(cell_hash);
    const double u = rng.Uniform();
    // Rotated so that the dark grains do not line up with any lattice.
    constexpr double kScale = 1.5 / 4.0;
    const double dark_field = GradientNoise((0.8 * sx - 0.6 * sy) * kScale,
                                            (0.6 * sx + 0.8 * sy) * kScale, tile_seed ^ 0x9e37ULL);
    if (dark_field > 0.35) return 0.12 + 0.12 * u;
    if (u < 0.3) return 0.6 + 0.07 * rng.Uniform();  // quartz
    return 0.67 + 0.08 * rng.Uniform();              // feldspar
  }

  uint64_t tile_seed_;
  uint64_t gloss_seed_;
};

// ---------------------------------------------------------------------------------------------
// Carpet: tufts of fibres on a 2.8 mm grid. Each tuft is an ellipse with its own jitter (+-0.15
// pitch), orientation, size, brightness, height and fibre strokes (value noise stretched along
// the tuft's long axis); the gaps between tufts are in shadow. Tufts reach at most 0.95 pitch
// from their cell centre, so a point only visits the 2x2 nearest cells; the (up to four) tufts
// over it are composited back to front by height, each with its anti-aliased coverage.
class CarpetTexture : public GroundTexture {
 public:
  explicit CarpetTexture(uint64_t seed)
      : tuft_seed_(SubSeed(seed, 31)), dye_seed_(SubSeed(seed, 32)) {}

  float Albedo(double x_mm, double y_mm) const override {
    constexpr double kPitch = 2.8;
    constexpr double kInvPitch = 1.0 / kPitch;
    int64_t x0 = 0;
    int64_t y0 = 0;
    NearestCellBlock(x_mm * kInvPitch, y_mm * kInvPitch, &x0, &y0);
    struct Layer {
      double height;
      double coverage;
      double value;
    };
    Layer layers[4];
    int n = 0;
    for (int64_t j = y0; j <= y0 + 1; ++j) {
      for (int64_t i = x0; i <= x0 + 1; ++i) {
        const uint64_t h = HashCell(i, j, tuft_seed_);
        CellRng rng(h);
        const double cx = (static_cast<double>(i) + 0.5 + rng.Uniform(-0.15, 0.15)) * kPitch;
        const double cy = (static_cast<double>(j) + 0.5 + rng.Uniform(-0.15, 0.15)) * kPitch;
        const double semi_major = rng.Uniform(0.65, 0.8) * kPitch;
        const double semi_minor = rng.Uniform(0.42, 0.55) * kPitch;
        const double dx = x_mm - cx;
        const double dy = y_mm - cy;
        const double reach = semi_major + kEdgeBlurMm;
        if (dx * dx + dy * dy > reach * reach) continue;
        // Orientation as a normalised random vector: no trigonometry in the inner loop.
        double ca = rng.Uniform(-1.0, 1.0);
        double sa = rng.Uniform(0.0, 1.0);
        const double norm = 1.0 / (std::sqrt(ca * ca + sa * sa) + 1e-12);
        ca *= norm;
        sa *= norm;
        const double u = dx * ca + dy * sa;   // along the fibres
        const double w = -dx * sa + dy * ca;  // across the fibres
        const double r = std::sqrt((u * u) / (semi_major * semi_major) +
                                   (w * w) / (semi_minor * semi_minor));
        // r is in semi-axis units; blur over one sample footprint.
        const double blur = kEdgeBlurMm / semi_minor;
        const double coverage = 1.0 - Smoothstep(1.0 - blur, 1.0 + blur, r);
        if (coverage <= 0.0) continue;
        const double brightness = rng.Uniform(0.46, 0.6);
        const double height = rng.Uniform();
        const double fibres = ValueNoise(u * (1.0 / 0.9), w * (1.0 / 0.16), h);
        const double shade = 0.8 + 0.2 * (1.0 - r * r);
        layers[n++] = {height, coverage, brightness * shade * (1.0 + 0.15 * fibres)};
      }
    }
    // Back to front: lowest tuft first.
    for (int a = 1; a < n; ++a) {
      for (int b = a; b > 0 && layers[b].height < layers[b - 1].height; --b) {
        std::swap(layers[b], layers[b - 1]);
      }
    }
    double value = 0.42;  // shadow at the backing
    for (int k = 0; k < n; ++k) value = Lerp(value, layers[k].value, layers[k].coverage);
    const double dye = 1.0 + 0.06 * ValueNoise(x_mm * (1.0 / 40.0), y_mm * (1.0 / 40.0), dye_seed_);
    return static_cast<float>(Clamp01(value * dye));
  }

 private:
  uint64_t tuft_seed_;
  uint64_t dye_seed_;
};

// ---------------------------------------------------------------------------------------------
// Ceramic tiles: large near-uniform tiles (edge length 200-300 mm drawn from the seed) with a
// slight per-tile tone, faint fine speckle, a few darker specks, a soft bevel at the tile edges
// and straight grout lines. Deliberately poor in features (paper Sec. V: tiles and wood are the
// hard cases): almost everything is below SIFT's contrast threshold.
class TilesTexture : public GroundTexture {
 public:
  explicit TilesTexture(uint64_t seed)
      : tile_seed_(SubSeed(seed, 41)),
        speckle_seed_(SubSeed(seed, 42)),
        fleck_seed_(SubSeed(seed, 43)) {
    CellRng rng(SubSeed(seed, 40));
    tile_mm_ = rng.Uniform(200.0, 300.0);
    half_grout_mm_ = rng.Uniform(1.25, 2.0);
  }

  float Albedo(double x_mm, double y_mm) const override {
    const double tx = std::floor(x_mm / tile_mm_);
    const double ty = std::floor(y_mm / tile_mm_);
    const double lx = x_mm - tx * tile_mm_;
    const double ly = y_mm - ty * tile_mm_;
    const double seam = std::min(std::min(lx, tile_mm_ - lx), std::min(ly, tile_mm_ - ly));
    const double grout_cov = 1.0 - Smoothstep(half_grout_mm_ - 0.5 * kEdgeBlurMm,
                                              half_grout_mm_ + 0.5 * kEdgeBlurMm, seam);
    const double grout =
        0.45 + 0.05 * ValueNoise(x_mm * (1.0 / 0.6), y_mm * (1.0 / 0.6), speckle_seed_ ^ 1);
    if (grout_cov >= 1.0) return static_cast<float>(grout);
    CellRng tile_rng(HashCell(static_cast<int64_t>(tx), static_cast<int64_t>(ty), tile_seed_));
    double tone = 0.78 + tile_rng.Uniform(-0.03, 0.03);
    tone += 0.018 * Fbm(x_mm * (1.0 / 2.0), y_mm * (1.0 / 2.0), speckle_seed_, 2);
    tone -= Fleck(x_mm, y_mm);
    // Rounded tile edge: darker over the last 1.5 mm before the grout.
    tone *= 0.9 + 0.1 * Smoothstep(half_grout_mm_, half_grout_mm_ + 1.5, seam);
    return static_cast<float>(Clamp01(Lerp(tone, grout, grout_cov)));
  }

 private:
  // Sparse darker specks of the glaze, 0.3-0.8 mm across.
  double Fleck(double x_mm, double y_mm) const {
    constexpr double kCell = 4.0;
    const double cx = std::floor(x_mm / kCell);
    const double cy = std::floor(y_mm / kCell);
    CellRng rng(HashCell(static_cast<int64_t>(cx), static_cast<int64_t>(cy), fleck_seed_));
    if (!rng.Bernoulli(0.06)) return 0.0;
    const double r = rng.Uniform(0.15, 0.4);
    const double px = cx * kCell + r + rng.Uniform() * (kCell - 2.0 * r);
    const double py = cy * kCell + r + rng.Uniform() * (kCell - 2.0 * r);
    const double d = std::hypot(x_mm - px, y_mm - py);
    return rng.Uniform(0.04, 0.1) *
           (1.0 - Smoothstep(r - 0.5 * kEdgeBlurMm, r + 0.5 * kEdgeBlurMm, d));
  }

  uint64_t tile_seed_;
  uint64_t speckle_seed_;
  uint64_t fleck_seed_;
  double tile_mm_ = 250.0;
  double half_grout_mm_ = 1.5;
};

// ---------------------------------------------------------------------------------------------
// Wood planks: rows along x, 80-150 mm wide (row borders jittered around a 115 mm pitch), each
// row cut into planks of its own length with staggered joints. Inside a plank the grain is a
// set of low-contrast stripes along x, warped by noise and bent around occasional knots; the
// contrast is kept low so a frame has few SIFT features (paper Sec. V: wood is the hardest).
class WoodTexture : public GroundTexture {
 public:
  explicit WoodTexture(uint64_t seed)
      : row_seed_(SubSeed(seed, 51)),
        plank_seed_(SubSeed(seed, 52)),
        grain_seed_(SubSeed(seed, 53)),
        knot_seed_(SubSeed(seed, 54)) {}

  float Albedo(double x_mm, double y_mm) const override {
    constexpr double kRowPitch = 115.0;
    constexpr double kHalfSeam = 0.3;
    // Row of y: borders at k * pitch + jitter(k), jitter within +-20 mm.
    int64_t row = static_cast<int64_t>(std::floor(y_mm / kRowPitch));
    double top = RowBorder(row);
    if (y_mm < top) {
      --row;
      top = RowBorder(row);
    } else {
      const double next = RowBorder(row + 1);
      if (y_mm >= next) {
        ++row;
        top = next;
      }
    }
    const double bottom = RowBorder(row + 1);
    CellRng row_rng(HashCell(row, row_seed_));
    const double plank_len = row_rng.Uniform(600.0, 1400.0);
    const double offset = row_rng.Uniform(0.0, plank_len);
    const double px = x_mm - offset;
    const double plank_f = std::floor(px / plank_len);
    const int64_t plank = static_cast<int64_t>(plank_f);
    const double u = px - plank_f * plank_len;  // along the plank
    const double v = y_mm - top;                // across the plank
    const double seam = std::min(std::min(u, plank_len - u), std::min(v, bottom - y_mm));

    const uint64_t plank_hash = HashCell(row, plank, plank_seed_);
    CellRng rng(plank_hash);
    const double base = rng.Uniform(0.5, 0.62);
    const double stripe_mm = rng.Uniform(1.5, 3.0);
    const double grain_contrast = rng.Uniform(0.035, 0.06);

    // Grain coordinate: across-plank position, warped slowly along the plank.
    double g = v + 6.0 * ValueNoise(u * (1.0 / 180.0), v * (1.0 / 60.0), plank_hash) +
               1.5 * ValueNoise(u * (1.0 / 45.0), v * (1.0 / 12.0), plank_hash ^ 7);
    double knot_dark = 0.0;
    g += Knot(u, v, row, plank, &knot_dark);
    const double rings = Wave(g / stripe_mm);
    const double streaks = ValueNoise(u * (1.0 / 6.0), g * (1.0 / 0.5), grain_seed_);
    double tone = base * (1.0 + grain_contrast * rings + 0.03 * streaks);
    tone *= 1.0 - knot_dark;
    const double seam_cov = 1.0 - Smoothstep(kHalfSeam - 0.5 * kEdgeBlurMm,
                                             kHalfSeam + 0.5 * kEdgeBlurMm, seam);
    tone = Lerp(tone, 0.18, seam_cov);
    return static_cast<float>(Clamp01(tone));
  }

 private:
  double RowBorder(int64_t k) const {
    return static_cast<double>(k) * 115.0 + 40.0 * (UnitFromHash(HashCell(k, row_seed_)) - 0.5);
  }

  // Grain displacement (mm) around a knot near (u, v) of a plank and the knot's darkening.
  // Knots live in 300 mm cells along the plank, one in four cells.
  double Knot(double u, double v, int64_t row, int64_t plank, double* dark) const {
    constexpr double kCell = 300.0;
    const int64_t c = static_cast<int64_t>(std::floor(u / kCell));
    const uint64_t plank_seed = HashCell(row, plank, knot_seed_);
    double shift = 0.0;
    for (int64_t k = c - 1; k <= c + 1; ++k) {
      CellRng rng(HashCell(k, plank_seed));
      if (!rng.Bernoulli(0.25)) continue;
      const double ku = (static_cast<double>(k) + rng.Uniform()) * kCell;
      const double kv = rng.Uniform(15.0, 100.0);
      const double radius = rng.Uniform(3.0, 9.0);
      const double du = (u - ku) / (3.0 * radius);  // knots are stretched along the grain
      const double dv = (v - kv) / radius;
      const double d2 = du * du + dv * dv;
      if (d2 > 16.0) continue;
      // Grain flows around the knot; inside it, concentric rings and darker wood.
      shift += radius * 1.5 * std::exp(-0.5 * d2) * (dv >= 0.0 ? 1.0 : -1.0) *
               Smoothstep(0.0, 0.3, std::fabs(dv));
      const double r = std::sqrt(du * du * 9.0 + dv * dv);
      const double inside = 1.0 - Smoothstep(0.8, 1.0, r);
      *dark = std::max(*dark, inside * (0.25 + 0.06 * Wave(r * radius / 0.9)));
    }
    return shift;
  }

  uint64_t row_seed_;
  uint64_t plank_seed_;
  uint64_t grain_seed_;
  uint64_t knot_seed_;
};

}  // namespace

std::vector<TextureFamily> AllTextureFamilies() {
  return {TextureFamily::kAsphalt, TextureFamily::kCoarseAsphalt, TextureFamily::kConcrete,
          TextureFamily::kGranite, TextureFamily::kCarpet,        TextureFamily::kTiles,
          TextureFamily::kWood};
}

std::string TextureFamilyName(TextureFamily family) {
  switch (family) {
    case TextureFamily::kAsphalt:
      return "asphalt";
    case TextureFamily::kCoarseAsphalt:
      return "coarse-asphalt";
    case TextureFamily::kConcrete:
      return "concrete";
    case TextureFamily::kGranite:
      return "granite";
    case TextureFamily::kCarpet:
      return "carpet";
    case TextureFamily::kTiles:
      return "tiles";
    case TextureFamily::kWood:
      return "wood";
  }
  throw std::invalid_argument("TextureFamilyName: unknown family value " +
                              std::to_string(static_cast<int>(family)));
}

TextureFamily ParseTextureFamily(const std::string& name) {
  std::string valid;
  for (TextureFamily family : AllTextureFamilies()) {
    const std::string candidate = TextureFamilyName(family);
    if (candidate == name) return family;
    valid += (valid.empty() ? "" : ", ") + candidate;
  }
  throw std::invalid_argument("unknown texture family '" + name + "' (valid: " + valid + ")");
}

std::unique_ptr<GroundTexture> MakeGroundTexture(TextureFamily family, uint64_t seed) {
  switch (family) {
    case TextureFamily::kAsphalt:
      return std::make_unique<AsphaltTexture>(FineAsphaltParams(), seed);
    case TextureFamily::kCoarseAsphalt:
      return std::make_unique<AsphaltTexture>(CoarseAsphaltParams(), seed);
    case TextureFamily::kConcrete:
      return std::make_unique<ConcreteTexture>(seed);
    case TextureFamily::kGranite:
      return std::make_unique<GraniteTexture>(seed);
    case TextureFamily::kCarpet:
      return std::make_unique<CarpetTexture>(seed);
    case TextureFamily::kTiles:
      return std::make_unique<TilesTexture>(seed);
    case TextureFamily::kWood:
      return std::make_unique<WoodTexture>(seed);
  }
  throw std::invalid_argument("MakeGroundTexture: unknown family value " +
                              std::to_string(static_cast<int>(family)));
}

}  // namespace mgps
