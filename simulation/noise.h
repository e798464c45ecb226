// Building blocks of the procedural ground textures: lattice hashing, value / gradient noise,
// fBm and cellular (Worley / Voronoi) patterns.
//
// Every random number is a pure function of integer lattice coordinates and a seed, hashed over
// the full 64-bit coordinates. There is no permutation table (a 256-entry table would make every
// texture repeat every 256 cells) and no global state, so all functions are thread-safe and the
// patterns never repeat. Everything is inline because the textures call these functions millions
// of times per frame and need them folded into their own loops.
//
// Units: the functions work in lattice units (one cell = 1); textures scale their millimetre
// coordinates before calling them.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>

namespace mgps {

// floor() for |x| < 2^63 without a libm call: x86-64's baseline (SSE2) has no rounding
// instruction, so std::floor is a function call, and the textures take several per sample.
inline double FastFloor(double x) {
  const double t = static_cast<double>(static_cast<int64_t>(x));
  return t > x ? t - 1.0 : t;  // taken only for negative x: predictable
}

// splitmix64's finalizer: a bijection of 64-bit words with full avalanche.
inline uint64_t Mix64(uint64_t z) {
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

// An independent seed for a named sub-layer of a texture (stones, pores, ...), so that the layers
// of one texture are uncorrelated while all follow from the texture's seed.
inline uint64_t SubSeed(uint64_t seed, uint64_t layer) {
  return Mix64(seed ^ Mix64(layer + 0x632be59bd9b4e019ULL));
}

// Hash of a 1-D cell index. Mixing twice keeps neighbouring indices uncorrelated.
inline uint64_t HashCell(int64_t ix, uint64_t seed) {
  return Mix64(seed ^ Mix64(static_cast<uint64_t>(ix) * 0x9e3779b97f4a7c15ULL));
}

// Hash of a 2-D cell: each coordinate goes through its own mixing round, so no linear
// combination of (ix, iy) collides (a single round of seed + a*ix + b*iy would repeat wherever
// a*dx + b*dy wraps to 0 mod 2^64). Split in two so that loops over a block of cells hash each
// row once: HashCell(ix, iy, seed) == HashInRow(ix, RowHash(iy, seed)).
inline uint64_t RowHash(int64_t iy, uint64_t seed) {
  return Mix64(seed ^ (static_cast<uint64_t>(iy) * 0xc2b2ae3d27d4eb4fULL));
}
inline uint64_t HashInRow(int64_t ix, uint64_t row_hash) {
  return Mix64(row_hash ^ (static_cast<uint64_t>(ix) * 0x9e3779b97f4a7c15ULL));
}
inline uint64_t HashCell(int64_t ix, int64_t iy, uint64_t seed) {
  return HashInRow(ix, RowHash(iy, seed));
}

// Uniform in [0, 1) from the top 53 bits. (Converting through int64_t matters: an unsigned
// 64-bit to double conversion is a branchy sequence on x86-64 without AVX-512.)
inline double UnitFromHash(uint64_t h) {
  return static_cast<double>(static_cast<int64_t>(h >> 11)) * (1.0 / 9007199254740992.0);
}
// Two uniforms in [0, 1) from one hash (32 bits each): enough for positions inside a cell.
inline double HighUnit(uint64_t h) {
  return static_cast<double>(static_cast<int64_t>(h >> 32)) * (1.0 / 4294967296.0);
}
inline double LowUnit(uint64_t h) {
  return static_cast<double>(static_cast<int64_t>(h & 0xffffffffULL)) * (1.0 / 4294967296.0);
}

// A short deterministic stream of random numbers for the attributes of one cell (position,
// size, tone, ...): seeded by the cell's hash, it lives on the stack of the evaluating call.
// Uniform() hands out 16-bit lanes, four per mixing round, because a texture sample draws many
// attributes for several cells; 1/65536 resolution is far finer than any attribute needs.
class CellRng {
 public:
  // The stream starts one mixing round away from the hash, so its values are independent of
  // anything the caller already derived from the hash itself (e.g. a Voronoi site position).
  explicit CellRng(uint64_t cell_hash) : state_(cell_hash) { Refill(); }
  // A full-width random word (independent of the 16-bit lanes).
  uint64_t NextU64() {
    state_ += 0x9e3779b97f4a7c15ULL;
    return Mix64(state_ ^ 0xa0761d6478bd642fULL);
  }
  // Uniform in [0, 1), multiples of 1/65536.
  double Uniform() {
    if (lanes_left_ == 0) Refill();
    const double u = static_cast<double>(static_cast<int>(lanes_ & 0xffffu)) * (1.0 / 65536.0);
    lanes_ >>= 16;
    --lanes_left_;
    return u;
  }
  // Uniform in [lo, hi).
  double Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform(); }
  // True with probability p.
  bool Bernoulli(double p) { return Uniform() < p; }

 private:
  void Refill() {
    state_ += 0x9e3779b97f4a7c15ULL;
    lanes_ = Mix64(state_);
    lanes_left_ = 4;
  }

  uint64_t state_;
  uint64_t lanes_ = 0;
  int lanes_left_ = 0;
};

// Poisson-distributed count with mean `mean` from one uniform u (inverse CDF), capped at
// max_count. Cells use it to decide how many sparse objects (scratches, stains) they hold.
// p0 = exp(-mean): a caller drawing many counts of one mean precomputes it (std::exp per cell
// costs more than a whole wear layer).
inline int PoissonFromUniform(double mean, double u, int max_count, double p0) {
  double p = p0;
  double cdf = p;
  int k = 0;
  while (u > cdf && k < max_count) {
    ++k;
    p *= mean / k;
    cdf += p;
  }
  return k;
}
inline int PoissonFromUniform(double mean, double u, int max_count) {
  return PoissonFromUniform(mean, u, max_count, std::exp(-mean));
}

// Cubic smoothstep of t clamped to [0, 1].
inline double Smoothstep01(double t) {
  t = std::min(1.0, std::max(0.0, t));  // minsd / maxsd, no branches
  return t * t * (3.0 - 2.0 * t);
}
// 0 below edge0, 1 above edge1, cubic between: the anti-aliased step of every edge in the
// textures (edge1 - edge0 is the blur width, about one sample footprint).
// Written with a reciprocal so that constant edges fold into one multiplication.
inline double Smoothstep(double edge0, double edge1, double x) {
  return Smoothstep01((x - edge0) * (1.0 / (edge1 - edge0)));
}

inline double Lerp(double a, double b, double t) { return a + (b - a) * t; }

inline double Clamp01(double v) { return std::min(1.0, std::max(0.0, v)); }

// Quintic fade of Perlin's improved noise: C2-continuous, so the noise has no visible grid
// creases in its gradient (which SIFT would pick up as lattice-aligned features).
inline double Fade(double t) { return t * t * t * (t * (t * 6.0 - 15.0) + 10.0); }

// Signed uniform in [-1, 1) from a hash.
inline double SignedFromHash(uint64_t h) { return UnitFromHash(h) * 2.0 - 1.0; }

// Value noise in [-1, 1]: random values at integer lattice points, quintic interpolation.
// Band-limited to wavelengths of about 2 cells and longer.
inline double ValueNoise(double x, double y, uint64_t seed) {
  const double fx = FastFloor(x);
  const double fy = FastFloor(y);
  const int64_t ix = static_cast<int64_t>(fx);
  const int64_t iy = static_cast<int64_t>(fy);
  const double u = Fade(x - fx);
  const double v = Fade(y - fy);
  const uint64_t row0 = RowHash(iy, seed);
  const uint64_t row1 = RowHash(iy + 1, seed);
  const double a = SignedFromHash(HashInRow(ix, row0));
  const double b = SignedFromHash(HashInRow(ix + 1, row0));
  const double c = SignedFromHash(HashInRow(ix, row1));
  const double d = SignedFromHash(HashInRow(ix + 1, row1));
  return Lerp(Lerp(a, b, u), Lerp(c, d, u), v);
}

// 1-D value noise in [-1, 1] (grain along a wood plank, wobble along a crack).
inline double ValueNoise1(double x, uint64_t seed) {
  const double fx = FastFloor(x);
  const int64_t ix = static_cast<int64_t>(fx);
  const double a = SignedFromHash(HashCell(ix, seed));
  const double b = SignedFromHash(HashCell(ix + 1, seed));
  return Lerp(a, b, Fade(x - fx));
}

// Gradient (Perlin-style) noise, roughly in [-1, 1], zero at lattice points. Smoother spectrum
// than value noise (no energy at the lattice frequency), used where blockiness would show.
inline double GradientNoise(double x, double y, uint64_t seed) {
  const double fx = FastFloor(x);
  const double fy = FastFloor(y);
  const int64_t ix = static_cast<int64_t>(fx);
  const int64_t iy = static_cast<int64_t>(fy);
  const double tx = x - fx;
  const double ty = y - fy;
  auto corner = [&](int64_t cx, int64_t cy, double dx, double dy) {
    const uint64_t h = HashCell(cx, cy, seed);
    const double gx = HighUnit(h) * 2.0 - 1.0;
    const double gy = LowUnit(h) * 2.0 - 1.0;
    return gx * dx + gy * dy;
  };
  const double u = Fade(tx);
  const double v = Fade(ty);
  const double a = corner(ix, iy, tx, ty);
  const double b = corner(ix + 1, iy, tx - 1.0, ty);
  const double c = corner(ix, iy + 1, tx, ty - 1.0);
  const double d = corner(ix + 1, iy + 1, tx - 1.0, ty - 1.0);
  return 1.6 * Lerp(Lerp(a, b, u), Lerp(c, d, u), v);
}

// Fractional Brownian motion of value noise, normalised to [-1, 1]: `octaves` layers, the first
// with lattice spacing 1, each next one `lacunarity` times finer and `gain` times weaker. Each
// octave is rotated by an irrational angle and has its own seed, so the lattices never line up.
// The caller picks the base scale so that the finest octave stays above ~0.1 mm (band limit).
inline double Fbm(double x, double y, uint64_t seed, int octaves, double lacunarity = 2.0,
                  double gain = 0.5) {
  // cos / sin of 0.61 rad (~35 degrees).
  constexpr double kC = 0.8196106;
  constexpr double kS = 0.5728674;
  double sum = 0.0;
  double norm = 0.0;
  double amplitude = 1.0;
  for (int i = 0; i < octaves; ++i) {
    sum += amplitude * ValueNoise(x, y, seed + static_cast<uint64_t>(i) * 0x9e3779b97f4a7c15ULL);
    norm += amplitude;
    amplitude *= gain;
    const double rx = kC * x - kS * y;
    const double ry = kS * x + kC * y;
    x = rx * lacunarity + 17.31;
    y = ry * lacunarity - 9.77;
  }
  return sum / norm;
}

// The 3x3 block of lattice cells around a query (x, y) of a pattern with one site per cell,
// jittered by up to `jitter` cells (clamped to max_jitter): the query's cell (ix, iy) and its
// corner (fx, fy), and lo = (1 - jitter) / 2, the lowest site offset within a cell.
struct SiteBlock {
  SiteBlock(double x, double y, double requested_jitter, double max_jitter)
      : jitter(requested_jitter > max_jitter ? max_jitter : requested_jitter),
        fx(FastFloor(x)),
        fy(FastFloor(y)),
        ix(static_cast<int64_t>(fx)),
        iy(static_cast<int64_t>(fy)),
        lo(0.5 - 0.5 * jitter) {}
  // The hashes of the 9 cells' sites, row by row: hashes[3 * (j + 1) + (i + 1)] of cell
  // (ix + i, iy + j), i and j in -1..1.
  void CellHashes(uint64_t seed, uint64_t hashes[9]) const {
    for (int j = 0; j < 3; ++j) {
      const uint64_t row = RowHash(iy + j - 1, seed);
      for (int i = 0; i < 3; ++i) hashes[j * 3 + i] = HashInRow(ix + i - 1, row);
    }
  }
  double jitter;
  double fx;
  double fy;
  int64_t ix;
  int64_t iy;
  double lo;
};

// The nearest site of a cellular pattern to a query point.
struct NearestSite {
  // Hash of the lattice cell owning the nearest site (identifies its region).
  uint64_t cell_hash = 0;
  // Query minus nearest site, lattice units.
  double dx = 0.0;
  double dy = 0.0;
  // Distance to the nearest site.
  double f1 = 0.0;
};

// The nearest Voronoi site of a query point and its distance to the cell border.
struct VoronoiSample : NearestSite {
  // Hash of the cell of the neighbouring region across the closest border.
  uint64_t neighbor_hash = 0;
  // Euclidean distance to the closest border of the region (the bisector of the two sites):
  // the exact quantity to inset stones and to anti-alias region edges with, unlike F2 - F1.
  double edge = 0.0;
};

// Voronoi diagram of one jittered site per unit cell (jitter in [0, 0.75]: 0 = square grid;
// larger values are clamped). Sites come from the 3x3 cells around the query. That holds the
// nearest site exactly for jitter <= 0.65 (the own cell's site is within sqrt(2) (1 + j) / 2,
// any site outside the block beyond 1.5 - j / 2), and the sites whose bisectors bound the region
// near the query: against an exhaustive search on 2e7 random points, jitter 0.65 gave no
// difference and jitter 0.75 two border distances, both at points more than 0.3 cells from the
// border (where no stone inset or edge blur looks). Costs 9 hashes.
inline VoronoiSample Voronoi(double x, double y, uint64_t seed, double jitter) {
  const SiteBlock b(x, y, jitter, 0.75);
  const double ox = b.fx - x + b.lo - 1.0;
  const double oy = b.fy - y + b.lo - 1.0;
  double px[9];
  double py[9];
  double d2[9];
  uint64_t hs[9];
  b.CellHashes(seed, hs);
  for (int k = 0; k < 9; ++k) {
    px[k] = ox + k % 3 + b.jitter * HighUnit(hs[k]);
    py[k] = oy + k / 3 + b.jitter * LowUnit(hs[k]);
    d2[k] = px[k] * px[k] + py[k] * py[k];
  }
  // Minimum searches carry the value in a register: indexing d2[best] would chain a load
  // through every iteration.
  int best = 0;
  double best_d2 = d2[0];
  for (int k = 1; k < 9; ++k) {
    const bool closer = d2[k] < best_d2;
    best_d2 = closer ? d2[k] : best_d2;
    best = closer ? k : best;
  }
  // Distance from the query (origin) to the bisector of a (nearest) and b is
  // (|b|^2 - |a|^2) / (2 |b - a|); the search runs on its square, in float (the divisions
  // dominate the cost; they are independent and pipeline, and float divides faster).
  const double ax = px[best];
  const double ay = py[best];
  d2[best] = 1e30;  // never its own neighbour
  float ratio[9];
  for (int k = 0; k < 9; ++k) {
    const float num = static_cast<float>(d2[k] - best_d2);
    const float ex = static_cast<float>(px[k] - ax);
    const float ey = static_cast<float>(py[k] - ay);
    ratio[k] = num * num / (ex * ex + ey * ey + 1e-30f);
  }
  int neighbor = best == 0 ? 1 : 0;
  float best_ratio = ratio[neighbor];
  for (int k = 0; k < 9; ++k) {
    const bool closer = ratio[k] < best_ratio;
    best_ratio = closer ? ratio[k] : best_ratio;
    neighbor = closer ? k : neighbor;
  }
  VoronoiSample s;
  s.cell_hash = hs[best];
  s.neighbor_hash = hs[neighbor];
  s.dx = -ax;
  s.dy = -ay;
  s.f1 = std::sqrt(best_d2);
  s.edge = 0.5 * std::sqrt(best_ratio);
  return s;
}

// The two nearest sites of a cellular (Worley) pattern, for regions whose borders only need
// anti-aliasing, not an exact inset: (f2 - f1) / 2 is a stand-in for the border distance that is
// exact on the bisector and grows about as fast near it.
struct WorleySample : NearestSite {
  // Hash of the cell of the second-nearest site, and the distance to it.
  uint64_t second_hash = 0;
  double f2 = 0.0;
};

// Worley pattern with one site per unit cell, searched over the 3x3 cells around the query;
// cheaper than Voronoi() (no bisector distances). Jitter is capped at 0.65 so that the nearest
// site is always in the block (the own cell's site is within sqrt(2) (1 + j) / 2, any site
// outside beyond 1.5 - j / 2); f2 can be slightly overestimated far from borders, where it does
// not matter.
inline WorleySample Worley(double x, double y, uint64_t seed, double jitter) {
  const SiteBlock b(x, y, jitter, 0.65);
  double d1 = 1e30;
  double d2 = 1e30;
  uint64_t h1 = 0;
  uint64_t h2 = 0;
  double dx1 = 0.0;
  double dy1 = 0.0;
  uint64_t hs[9];
  b.CellHashes(seed, hs);
  for (int k = 0; k < 9; ++k) {
    const uint64_t h = hs[k];
    const double sx = (b.fx - x) + (k % 3 - 1) + b.lo + b.jitter * HighUnit(h);
    const double sy = (b.fy - y) + (k / 3 - 1) + b.lo + b.jitter * LowUnit(h);
    const double d = sx * sx + sy * sy;
    if (d < d1) {
      d2 = d1;
      h2 = h1;
      d1 = d;
      h1 = h;
      dx1 = -sx;
      dy1 = -sy;
    } else if (d < d2) {
      d2 = d;
      h2 = h;
    }
  }
  WorleySample s;
  s.cell_hash = h1;
  s.second_hash = h2;
  s.dx = dx1;
  s.dy = dy1;
  s.f1 = std::sqrt(d1);
  s.f2 = std::sqrt(d2);
  return s;
}

// A cellular pattern of regions with their own values, anti-aliased at the borders: the value
// of the query is sum_k w_k v_k / sum_k w_k over the sites k of the 3x3 cells around it, with
// w_k = 1 - smoothstep(0, width, d_k^2 - d_1^2) (d_1 the nearest distance). The weights are
// continuous functions of the query (unlike blending only the nearest and second-nearest region,
// which jumps where the second and third swap near a junction), so the result is continuous
// everywhere; d_k^2 - d_1^2 is twice the site spacing times the distance to the border, so
// width ~ 2 * (blur / cell size). Exact (no site outside the block can weigh) for jitter <= 0.6
// and width <= 0.15 (d_1^2 <= 1.28, any site outside the block has d^2 >= 1.44). value(cell_hash,
// site_x, site_y) gets the site in lattice units and is only called for the few sites that weigh
// (usually one, two at a border).
template <typename SiteValue>
double BlendedCells(double x, double y, uint64_t seed, double jitter, double width,
                    SiteValue&& value) {
  const SiteBlock b(x, y, jitter, 0.6);
  double sx[9];
  double sy[9];
  double d2[9];
  uint64_t hs[9];
  double best = 1e30;
  b.CellHashes(seed, hs);
  for (int k = 0; k < 9; ++k) {
    sx[k] = b.fx + (k % 3 - 1) + b.lo + b.jitter * HighUnit(hs[k]);
    sy[k] = b.fy + (k / 3 - 1) + b.lo + b.jitter * LowUnit(hs[k]);
    const double dx = sx[k] - x;
    const double dy = sy[k] - y;
    d2[k] = dx * dx + dy * dy;
    best = std::min(best, d2[k]);
  }
  double sum = 0.0;
  double weight = 0.0;
  const double inv_width = 1.0 / width;
  for (int k = 0; k < 9; ++k) {
    const double t = (d2[k] - best) * inv_width;
    if (t >= 1.0) continue;
    const double w = 1.0 - Smoothstep01(t);
    sum += w * value(hs[k], sx[k], sy[k]);
    weight += w;
  }
  return sum / weight;
}

// Nearest lattice cells of a query for objects smaller than one cell around their cell centre:
// (x0, y0) is the lower-left of the 2x2 block of cells whose centres surround the query.
inline void NearestCellBlock(double x, double y, int64_t* x0, int64_t* y0) {
  *x0 = static_cast<int64_t>(FastFloor(x - 0.5));
  *y0 = static_cast<int64_t>(FastFloor(y - 0.5));
}

}  // namespace mgps
