// The seven procedural ground families, their names and the factory.
//
// Conventions shared by the families: coordinates in mm; every random attribute comes from a
// CellRng seeded by the hash of the integer cell that owns the object; edges are smoothstep ramps
// about kEdgeBlurMm wide (one sample footprint); no noise lattice is finer than 0.16 mm.
#include "simulation/texture.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include "simulation/noise.h"

namespace mgps {
namespace {

// Width of every anti-aliased edge (stone border, grout line, seam): one sample footprint of the
// 0.16 mm/px camera with 2x2 supersampling.
constexpr double kEdgeBlurMm = 0.08;

// A smooth periodic wave in [-1, 1] with period 1, cheaper than std::sin (a cubic-smoothed
// triangle wave); used for wood rings.
inline double Wave(double t) {
  const double f = t - FastFloor(t);
  const double p = 4.0 * std::fabs(f - 0.5) - 1.0;
  return p * (1.5 - 0.5 * p * p);
}

// Anti-aliased coverage of a band of half-width `half_width_mm` around a line at signed
// distance `distance_mm`: 1 on the band, 0 off it.
inline double BandCoverage(double distance_mm, double half_width_mm) {
  const double d = std::fabs(distance_mm);
  return 1.0 - Smoothstep(half_width_mm - 0.5 * kEdgeBlurMm, half_width_mm + 0.5 * kEdgeBlurMm, d);
}

// A point on a floor of square tiles of side `tile_mm` whose seams run along the tile borders:
// its tile (integer-valued tx, ty), its position inside the tile (lx, ly) and its distance to the
// nearest seam, mm. Granite and ceramic tiles lay their grout of half-width h over the seams:
// BandCoverage(seam, h).
struct TilePoint {
  double tx, ty;
  double lx, ly;
  double seam;
};
inline TilePoint LocateOnTiles(double x_mm, double y_mm, double tile_mm) {
  TilePoint p;
  p.tx = FastFloor(x_mm * (1.0 / tile_mm));
  p.ty = FastFloor(y_mm * (1.0 / tile_mm));
  p.lx = x_mm - p.tx * tile_mm;
  p.ly = y_mm - p.ty * tile_mm;
  p.seam = std::min(std::min(p.lx, tile_mm - p.lx), std::min(p.ly, tile_mm - p.ly));
  return p;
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
  // Probability that a region has no stone, that such a region is a pit, and how much darker
  // than the binder the pit gets at its deepest.
  double empty_prob;
  double pit_prob;
  double pit_depth;
  // Share of stones still coated with binder and their tone range relative to the binder.
  double coated_prob;
  double coated_lo;
  double coated_hi;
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
        inv_cell_(1.0 / params.cell_mm),
        inv_chip_cell_(params.chip_cell_mm > 0.0 ? 1.0 / params.chip_cell_mm : 0.0),
        stone_seed_(SubSeed(seed, 1)),
        sand_seed_(SubSeed(seed, 2)),
        chip_seed_(SubSeed(seed, 3)),
        outline_seed_(SubSeed(seed, 4)) {}

  float Albedo(double x_mm, double y_mm) const override {
    const VoronoiSample v = Voronoi(x_mm * inv_cell_, y_mm * inv_cell_, stone_seed_, 0.75);
    CellRng rng(v.cell_hash);
    const double gap = rng.Uniform(p_.gap_min_mm, p_.gap_max_mm);
    const double radius = rng.Uniform(0.4, 0.8) * p_.cell_mm;
    const double kind = rng.Uniform();
    const double sand = ValueNoise(x_mm * (1.0 / 0.3), y_mm * (1.0 / 0.3), sand_seed_);
    double binder = p_.binder_tone * (1.0 + p_.sand_amplitude * sand);
    const double edge_mm = v.edge * p_.cell_mm;
    // Rough outline: the border distance wobbles by a few percent of the stone size.
    const double rough = 0.03 * p_.cell_mm *
                         ValueNoise(x_mm * 4.0 * inv_cell_, y_mm * 4.0 * inv_cell_, outline_seed_);
    // Capped so that two stones never touch: at the region border a binder line remains.
    const double inside = std::min(std::min(edge_mm - gap, radius - v.f1 * p_.cell_mm) + rough,
                                   edge_mm - 0.5 * kEdgeBlurMm);
    const bool empty = kind < p_.empty_prob;
    if (p_.chip_cell_mm > 0.0 && (empty || inside < 0.5 * kEdgeBlurMm)) {
      binder = Chips(x_mm, y_mm, binder);
    }
    if (empty) {
      if (kind > p_.empty_prob * p_.pit_prob) return static_cast<float>(Clamp01(binder));
      // A pit: darker than the binder, with a soft rim.
      const double depth = Smoothstep(0.0, 0.4 * p_.cell_mm, inside);
      return static_cast<float>(Clamp01(binder * (1.0 - p_.pit_depth * depth)));
    }
    const double coverage = Smoothstep(-0.5 * kEdgeBlurMm, 0.5 * kEdgeBlurMm, inside);
    if (coverage <= 0.0) return static_cast<float>(Clamp01(binder));
    double tone = 0.0;
    if (kind < p_.empty_prob + p_.coated_prob) {
      tone = p_.binder_tone * rng.Uniform(p_.coated_lo, p_.coated_hi);
    } else if (rng.Bernoulli(p_.bright_prob)) {
      tone = rng.Uniform(p_.stone_hi, std::min(1.0, p_.stone_hi + 0.2));
    } else {
      tone = rng.Uniform(p_.stone_lo, p_.stone_hi);
    }
    // Rounded rim, a tilt towards a per-stone light direction, and grain on the face.
    const double light_x = rng.Uniform(-1.0, 1.0);
    const double light_y = rng.Uniform(-1.0, 1.0);
    const double rim = 0.85 + 0.15 * Smoothstep(0.0, 0.3 * p_.cell_mm, inside);
    const double tilt = 1.0 + 0.09 * (light_x * v.dx + light_y * v.dy);
    tone *= rim * tilt * (1.0 + 0.035 * sand);
    return static_cast<float>(Clamp01(Lerp(binder, tone, coverage)));
  }

 private:
  // Small chips filling the binder between the big stones (coarse asphalt).
  double Chips(double x_mm, double y_mm, double binder) const {
    const WorleySample c = Worley(x_mm * inv_chip_cell_, y_mm * inv_chip_cell_, chip_seed_, 0.65);
    CellRng rng(c.cell_hash);
    if (rng.Bernoulli(0.5)) return binder;
    const double radius = rng.Uniform(0.2, 0.45) * p_.chip_cell_mm;
    const double border = 0.5 * (c.f2 - c.f1) * p_.chip_cell_mm;
    const double inside = std::min(radius - c.f1 * p_.chip_cell_mm, border - 0.1);
    const double coverage = Smoothstep(-0.5 * kEdgeBlurMm, 0.5 * kEdgeBlurMm, inside);
    return Lerp(binder, binder * rng.Uniform(1.15, 1.7), coverage);
  }

  AsphaltParams p_;
  double inv_cell_;
  double inv_chip_cell_;
  uint64_t stone_seed_;
  uint64_t sand_seed_;
  uint64_t chip_seed_;
  uint64_t outline_seed_;
};

AsphaltParams FineAsphaltParams() {
  AsphaltParams p;
  p.cell_mm = 2.8;
  p.gap_min_mm = 0.1;
  p.gap_max_mm = 0.45;
  p.empty_prob = 0.12;
  p.pit_prob = 0.3;
  p.pit_depth = 0.35;
  p.coated_prob = 0.7;
  p.coated_lo = 1.04;
  p.coated_hi = 1.18;
  p.stone_lo = 0.5;
  p.stone_hi = 0.64;
  p.bright_prob = 0.12;
  p.binder_tone = 0.38;
  p.sand_amplitude = 0.1;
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
  p.pit_depth = 0.75;
  p.coated_prob = 0.15;
  p.coated_lo = 1.3;
  p.coated_hi = 2.2;
  p.stone_lo = 0.55;
  p.stone_hi = 0.82;
  p.bright_prob = 0.2;
  p.binder_tone = 0.17;
  p.sand_amplitude = 0.25;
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
    double tone = 0.43 + 0.1 * Fbm(x_mm * (1.0 / 80.0), y_mm * (1.0 / 80.0), mottle_seed_, 2);
    tone += 0.035 * Fbm(x_mm * (1.0 / 0.8), y_mm * (1.0 / 0.8), sand_seed_, 2, 2.6);
    tone += Spot(x_mm, y_mm, 0.8, grain_seed_, 0.35, 0.08, 0.25, 0.12);
    tone -= tone * Spot(x_mm, y_mm, 1.6, pore_seed_, 0.2, 0.15, 0.55, 0.62);
    tone -= tone * Spot(x_mm, y_mm, 7.0, hole_seed_, 0.25, 0.35, 1.0, 0.85);
    tone *= 1.0 - 0.45 * Crack(x_mm, y_mm);
    return static_cast<float>(Clamp01(tone));
  }

 private:
  // An oval spot (grain or pore) in a `cell_mm` cell with probability `prob`: mean radius in
  // [r_min, r_max] mm (small ones common), eccentricity up to 0.25, random orientation, placed
  // so that it never leaves its cell. Returns amplitude * U(0.5, 1) times its anti-aliased
  // coverage, with a soft profile so pores look like holes rather than stamps.
  static double Spot(double x_mm, double y_mm, double cell_mm, uint64_t seed, double prob,
                     double r_min, double r_max, double amplitude) {
    const double cx = FastFloor(x_mm * (1.0 / cell_mm));
    const double cy = FastFloor(y_mm * (1.0 / cell_mm));
    CellRng rng(HashCell(static_cast<int64_t>(cx), static_cast<int64_t>(cy), seed));
    if (!rng.Bernoulli(prob)) return 0.0;
    const double u = rng.Uniform();
    const double r = r_min + (r_max - r_min) * u * u;
    const double e = rng.Uniform(0.0, 0.25);
    const double reach = r * (1.0 + e) + 0.5 * kEdgeBlurMm;
    const double px = cx * cell_mm + reach + rng.Uniform() * (cell_mm - 2.0 * reach);
    const double py = cy * cell_mm + reach + rng.Uniform() * (cell_mm - 2.0 * reach);
    const double dx = x_mm - px;
    const double dy = y_mm - py;
    if (dx * dx + dy * dy >= reach * reach) return 0.0;
    const double a = amplitude * rng.Uniform(0.5, 1.0);
    double ox = rng.Uniform(-1.0, 1.0);
    double oy = rng.Uniform(-1.0, 1.0);
    const double norm = 1.0 / (std::sqrt(ox * ox + oy * oy) + 1e-9);
    ox *= norm;
    oy *= norm;
    const double du = (dx * ox + dy * oy) * (1.0 / (1.0 + e));
    const double dv = (dy * ox - dx * oy) * (1.0 / (1.0 - e));
    const double d = std::sqrt(du * du + dv * dv);
    const double outer = r + 0.5 * kEdgeBlurMm;
    const double coverage = 1.0 - Smoothstep(r - 0.5 * kEdgeBlurMm, outer, d);
    const double profile = 0.6 + 0.4 * (1.0 - d * d / (outer * outer));
    return a * coverage * profile;
  }

  // Coverage in [0, 1] of hairline cracks: wobbly segments of 80-300 mm, at most one per
  // 400 mm cell and kept inside it (with room for the wobble), so only the own cell is visited.
  double Crack(double x_mm, double y_mm) const {
    constexpr double kCell = 400.0;
    const double fx = FastFloor(x_mm * (1.0 / kCell));
    const double fy = FastFloor(y_mm * (1.0 / kCell));
    const uint64_t h = HashCell(static_cast<int64_t>(fx), static_cast<int64_t>(fy), crack_seed_);
    CellRng rng(h);
    if (!rng.Bernoulli(0.3)) return 0.0;
    const double length = rng.Uniform(80.0, 300.0);
    const double margin = 0.5 * length + 6.0;
    const double mx = fx * kCell + rng.Uniform(margin, kCell - margin);
    const double my = fy * kCell + rng.Uniform(margin, kCell - margin);
    // Direction: a random vector of [-1, 1]^2, normalised (no trigonometry; the slight
    // preference for diagonals does not show).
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
    const double wobble =
        3.0 * ValueNoise1(t * (1.0 / 15.0), h) + 0.6 * ValueNoise1(t * (1.0 / 2.5) + 100.0, h);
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
// Crystals are the cells of a 1.5 mm cellular pattern. A crystal is black (mica, hornblende)
// where a 4 mm gradient-noise field, read at the crystal's site, is high, so dark crystals
// gather into irregular grains of one to a few crystals (1-4 mm), as in real salt-and-pepper
// granite; the others are white feldspar or gray quartz. Crystal borders are anti-aliased by
// BlendedCells. Each tile seeds its own crystals, so the pattern breaks at the seams as cut
// stone does.
class GraniteTexture : public GroundTexture {
 public:
  explicit GraniteTexture(uint64_t seed)
      : tile_seed_(SubSeed(seed, 21)), gloss_seed_(SubSeed(seed, 22)) {}

  float Albedo(double x_mm, double y_mm) const override {
    constexpr double kTile = 300.0;
    constexpr double kHalfGrout = 1.25;
    const TilePoint tile = LocateOnTiles(x_mm, y_mm, kTile);
    const double grout_cov = BandCoverage(tile.seam, kHalfGrout);
    const double grout =
        grout_cov > 0.0 ? 0.3 + 0.04 * ValueNoise(x_mm * 2.0, y_mm * 2.0, gloss_seed_) : 0.0;
    if (grout_cov >= 1.0) return static_cast<float>(grout);
    const uint64_t crystal_seed =
        HashCell(static_cast<int64_t>(tile.tx), static_cast<int64_t>(tile.ty), tile_seed_);

    constexpr double kCell = 1.5;
    double tone = BlendedCells(tile.lx * (1.0 / kCell), tile.ly * (1.0 / kCell), crystal_seed, 0.6,
                               2.0 * kEdgeBlurMm / kCell,
                               [crystal_seed](uint64_t cell, double sx, double sy) {
                                 return CrystalTone(cell, sx, sy, crystal_seed);
                               });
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
    if (dark_field > 0.4) return 0.05 + 0.1 * u;
    if (u < 0.3) return 0.38 + 0.06 * rng.Uniform();  // quartz
    return 0.45 + 0.07 * rng.Uniform();               // feldspar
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
    // The tufts over the point; their fibre texture is evaluated later, only where visible.
    struct Layer {
      double height;
      double coverage;
      double brightness;
      double r2;  // squared elliptical radius (1 at the tuft's edge)
      double u;   // along the fibres, mm
      double w;   // across the fibres, mm
      uint64_t hash;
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
        // Orientation from the half-angle tangent t: (cos, sin) = ((1 - t^2), 2 t) / (1 + t^2)
        // is a unit vector with one division and no trigonometry; t in [-1, 1] spans the half
        // turn a tuft needs (slightly favouring the directions across x: a pile lay).
        const double t = rng.Uniform(-1.0, 1.0);
        const double inv = 1.0 / ((1.0 + t * t) * semi_major * semi_minor);
        const double ca = (1.0 - t * t) * inv;  // cos / (a b)
        const double sa = 2.0 * t * inv;        // sin / (a b)
        // In semi-axis units: u / a and w / b.
        const double ua = (dx * ca + dy * sa) * semi_minor;
        const double wb = (dy * ca - dx * sa) * semi_major;
        const double r2 = ua * ua + wb * wb;
        // The edge distance is about (r - 1) * semi_minor; blur over one sample footprint.
        const double r = std::sqrt(r2);
        const double coverage =
            1.0 - Smoothstep(-0.5 * kEdgeBlurMm, 0.5 * kEdgeBlurMm, (r - 1.0) * semi_minor);
        if (coverage <= 0.0) continue;
        const double brightness = rng.Uniform(0.4, 0.54);
        const double height = rng.Uniform();
        layers[n++] = {height, coverage, brightness, r2, ua * semi_major, wb * semi_minor, h};
      }
    }
    // Front to back (highest tuft first); stop once the tufts above cover the point.
    for (int a = 1; a < n; ++a) {
      for (int b = a; b > 0 && layers[b].height > layers[b - 1].height; --b) {
        std::swap(layers[b], layers[b - 1]);
      }
    }
    double value = 0.0;
    double transmit = 1.0;
    for (int k = 0; k < n && transmit > 0.0; ++k) {
      const Layer& l = layers[k];
      const double fibres = ValueNoise(l.u * (1.0 / 0.9), l.w * (1.0 / 0.16), l.hash);
      const double shade = 0.8 + 0.2 * (1.0 - l.r2);
      value += transmit * l.coverage * l.brightness * shade * (1.0 + 0.15 * fibres);
      transmit *= 1.0 - l.coverage;
    }
    value += transmit * 0.36;  // shadow at the backing
    const double dye = 1.0 + 0.06 * ValueNoise(x_mm * (1.0 / 40.0), y_mm * (1.0 / 40.0), dye_seed_);
    return static_cast<float>(Clamp01(value * dye));
  }

 private:
  uint64_t tuft_seed_;
  uint64_t dye_seed_;
};

// ---------------------------------------------------------------------------------------------
// Ceramic tiles: large near-uniform tiles (edge length 200-300 mm drawn from the seed) with a
// slight per-tile tone, faint fine mottling, sparse clusters of glaze specks, a soft bevel at the
// tile edges and straight grout lines. Deliberately poor in features (paper Sec. V: tiles and
// wood are the hard cases): almost everything is below SIFT's contrast threshold, and the grout
// lines only give features that look alike everywhere.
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
    const TilePoint tile = LocateOnTiles(x_mm, y_mm, tile_mm_);
    const double grout_cov = BandCoverage(tile.seam, half_grout_mm_);
    const double grout =
        grout_cov > 0.0
            ? 0.2 + 0.04 * ValueNoise(x_mm * (1.0 / 0.6), y_mm * (1.0 / 0.6), speckle_seed_ ^ 1)
            : 0.0;
    if (grout_cov >= 1.0) return static_cast<float>(grout);
    CellRng tile_rng(HashCell(static_cast<int64_t>(tile.tx), static_cast<int64_t>(tile.ty), tile_seed_));
    double tone = 0.43 + tile_rng.Uniform(-0.025, 0.025);
    tone += 0.012 * GradientNoise(x_mm * (1.0 / 1.5), y_mm * (1.0 / 1.5), speckle_seed_);
    tone += Specks(x_mm, y_mm);
    // Rounded tile edge: darker over the last 1.5 mm before the grout.
    tone *= 0.9 + 0.1 * Smoothstep(half_grout_mm_, half_grout_mm_ + 1.5, tile.seam);
    return static_cast<float>(Clamp01(Lerp(tone, grout, grout_cov)));
  }

 private:
  // Specks of the glaze: in one 3 mm cell in two, a cluster of one to three small discs
  // (0.15-0.5 mm radius) of one random contrast (0.015-0.145, cubed so that strong ones are
  // rare), mostly darker. Most clusters are too faint for SIFT; the few strong ones are the
  // tile's features, and clusters (not single dots) give them shapes that orient and describe
  // distinctively.
  double Specks(double x_mm, double y_mm) const {
    constexpr double kCell = 3.0;
    const double cx = FastFloor(x_mm * (1.0 / kCell));
    const double cy = FastFloor(y_mm * (1.0 / kCell));
    CellRng rng(HashCell(static_cast<int64_t>(cx), static_cast<int64_t>(cy), fleck_seed_));
    if (!rng.Bernoulli(0.6)) return 0.0;
    const double strength = rng.Uniform();
    const double contrast =
        (rng.Bernoulli(0.8) ? -1.0 : 1.0) * (0.02 + 0.2 * strength * strength);
    const int count = 1 + static_cast<int>(rng.Uniform() * 3.0);
    double coverage = 0.0;
    for (int k = 0; k < count; ++k) {
      const double r = rng.Uniform(0.15, 0.5);
      const double px = cx * kCell + r + rng.Uniform() * (kCell - 2.0 * r);
      const double py = cy * kCell + r + rng.Uniform() * (kCell - 2.0 * r);
      const double dx = x_mm - px;
      const double dy = y_mm - py;
      const double outer = r + 0.5 * kEdgeBlurMm;
      const double d2 = dx * dx + dy * dy;
      if (d2 >= outer * outer) continue;
      coverage = std::max(coverage, 1.0 - Smoothstep(r - 0.5 * kEdgeBlurMm, outer, std::sqrt(d2)));
    }
    return contrast * coverage;
  }

  uint64_t tile_seed_;
  uint64_t speckle_seed_;
  uint64_t fleck_seed_;
  double tile_mm_ = 250.0;
  double half_grout_mm_ = 1.5;
};

// ---------------------------------------------------------------------------------------------
// Wood planks: rows along x, 80-150 mm wide (row borders jittered around a 115 mm pitch), each
// row cut into planks of 600-1400 mm (its own length) with staggered joints. Inside a plank the
// grain is a set of growth-ring lines along x at irregular 1.5-4 mm spacing, warped by noise and
// bent around occasional knots, with short dark pores along it. Ring lines are long edges, which
// SIFT rejects, so the few features of a frame come from the pores and knots (paper Sec. V:
// wood is the hardest case).
class WoodTexture : public GroundTexture {
 public:
  explicit WoodTexture(uint64_t seed)
      : row_seed_(SubSeed(seed, 51)),
        plank_seed_(SubSeed(seed, 52)),
        grain_seed_(SubSeed(seed, 53)),
        knot_seed_(SubSeed(seed, 54)) {}

  float Albedo(double x_mm, double y_mm) const override {
    constexpr double kHalfSeam = 0.3;
    // Row of y: borders at k * pitch + jitter(k). A row's attributes come from the hash of its
    // top border, so finding the row and drawing its planks costs two or three hashes.
    const int64_t guess = static_cast<int64_t>(FastFloor(y_mm * (1.0 / kRowPitch)));
    uint64_t row_hash = HashCell(guess, row_seed_);
    uint64_t next_hash = HashCell(guess + 1, row_seed_);
    int64_t row = guess;
    double top = RowBorder(guess, row_hash);
    double bottom = RowBorder(guess + 1, next_hash);
    if (y_mm < top) {
      --row;
      bottom = top;
      row_hash = HashCell(row, row_seed_);
      top = RowBorder(row, row_hash);
    } else if (y_mm >= bottom) {
      ++row;
      top = bottom;
      row_hash = next_hash;
      bottom = RowBorder(row + 1, HashCell(row + 1, row_seed_));
    }
    CellRng row_rng(row_hash);
    const double plank_len = row_rng.Uniform(600.0, 1400.0);
    const double offset = row_rng.Uniform(0.0, plank_len);
    const double px = x_mm - offset;
    const double plank_f = FastFloor(px / plank_len);
    const int64_t plank = static_cast<int64_t>(plank_f);
    const double u = px - plank_f * plank_len;  // along the plank
    const double v = y_mm - top;                // across the plank
    const double seam = std::min(std::min(u, plank_len - u), std::min(v, bottom - y_mm));

    const uint64_t plank_hash = HashCell(row, plank, plank_seed_);
    CellRng rng(plank_hash);
    const double base = rng.Uniform(0.38, 0.48);
    const double stripe_mm = rng.Uniform(1.5, 4.0);
    const double grain_contrast = rng.Uniform(0.1, 0.16);

    // Grain coordinate: across-plank position, warped slowly along the plank.
    double g = v + 8.0 * ValueNoise(u * (1.0 / 220.0), v * (1.0 / 70.0), plank_hash);
    double knot_dark = 0.0;
    g += Knot(u, v, plank_hash, &knot_dark);
    // Growth rings: narrow dark late-wood bands at irregular spacing, their contrast drifting
    // along the plank.
    // One noise drives both the ring spacing and the broad figure (tone and ring contrast).
    const double figure = ValueNoise(u * (1.0 / 120.0), g * (1.0 / 8.5), plank_hash ^ 3);
    const double ring = Smoothstep(0.3, 1.0, Wave(g / stripe_mm + 1.2 * figure));
    const double strength = grain_contrast * (0.7 + 0.3 * figure);
    const double streaks = ValueNoise(u * (1.0 / 6.0), g * (1.0 / 0.5), grain_seed_);
    double tone =
        base * (1.0 - strength * ring + 0.025 * streaks + 0.05 * figure) - Pore(u, g, plank_hash);
    tone *= 1.0 - knot_dark;
    const double seam_cov = BandCoverage(seam, kHalfSeam);
    tone = Lerp(tone, 0.12, seam_cov);
    return static_cast<float>(Clamp01(tone));
  }

 private:
  // Pores: short dark dashes along the grain (1-2.8 mm long, 0.4-0.8 mm wide), in 6 x 1.5 mm
  // cells of the (along, grain) coordinates, kept inside their cell; 40% of the cells hold one,
  // most too faint for SIFT.
  static double Pore(double u, double g, uint64_t plank_hash) {
    constexpr double kAlong = 6.0;
    constexpr double kAcross = 1.5;
    const double cu = FastFloor(u * (1.0 / kAlong));
    const double cg = FastFloor(g * (1.0 / kAcross));
    CellRng rng(HashCell(static_cast<int64_t>(cu), static_cast<int64_t>(cg), plank_hash ^ 11));
    if (!rng.Bernoulli(0.4)) return 0.0;
    const double half_length = rng.Uniform(0.5, 1.4);
    const double half_width = rng.Uniform(0.2, 0.4);
    const double pu = cu * kAlong + half_length + rng.Uniform() * (kAlong - 2.0 * half_length);
    const double pg =
        cg * kAcross + half_width + 0.1 + rng.Uniform() * (kAcross - 2.0 * half_width - 0.2);
    const double t = std::fabs(u - pu) / half_length;
    if (t >= 1.0) return 0.0;
    const double strength = rng.Uniform();
    const double taper = 1.0 - t * t;
    return (0.01 + 0.25 * strength * strength) * taper * BandCoverage(g - pg, half_width * taper);
  }

  // Border k of the rows, from its hash: 80-150 mm wide rows.
  static double RowBorder(int64_t k, uint64_t border_hash) {
    return static_cast<double>(k) * kRowPitch + 35.0 * (UnitFromHash(border_hash) - 0.5);
  }

  static constexpr double kRowPitch = 115.0;

  // Grain displacement (mm) around a knot near (u, v) of a plank and the knot's darkening.
  // One 400 mm stretch of plank in four has a knot, placed so that its influence (3 radii
  // across, 9 along the grain) stays inside the stretch: only the own stretch is visited.
  double Knot(double u, double v, uint64_t plank_hash, double* dark) const {
    constexpr double kCell = 400.0;
    const double c = FastFloor(u * (1.0 / kCell));
    CellRng rng(HashCell(static_cast<int64_t>(c), plank_hash ^ knot_seed_));
    if (!rng.Bernoulli(0.25)) return 0.0;
    const double radius = rng.Uniform(3.0, 9.0);
    const double ku = c * kCell + 9.0 * radius + rng.Uniform() * (kCell - 18.0 * radius);
    const double kv = rng.Uniform(15.0, 100.0);
    const double du = (u - ku) / (3.0 * radius);  // knots are stretched along the grain
    const double dv = (v - kv) / radius;
    const double d2 = du * du + dv * dv;
    if (d2 > 9.0) return 0.0;
    // Grain flows around the knot (fading out by 3 radii); inside it, rings and darker wood.
    const double fade = 1.0 - Smoothstep(4.0, 9.0, d2);
    const double shift = radius * 1.5 * std::exp(-0.5 * d2) * fade * (dv >= 0.0 ? 1.0 : -1.0) *
                         Smoothstep(0.0, 0.3, std::fabs(dv));
    // The knot itself: a slightly oval dark disc, darkest at its rim and heart, faint rings.
    const double r = std::sqrt(du * du * 9.0 * 1.6 + dv * dv);
    const double inside = 1.0 - Smoothstep(0.85, 1.0, r);
    *dark = inside * (0.2 + 0.1 * r * r + 0.12 * (1.0 - Smoothstep(0.0, 0.3, r)) +
                      0.03 * Wave(r * radius * (1.0 / 1.3)));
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
