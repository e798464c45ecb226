// Procedural ground textures: reflectance as a deterministic function of world position and seed.
//
// Every family imitates one of the paper's datasets (Fig. 2, Table 1). A texture stores no image:
// it is evaluated point by point, so the ground is unbounded, costs no memory that grows with the
// area, and never repeats (all randomness comes from hashing integer lattice / cell coordinates
// with the seed). World coordinates are millimetres, x right, y down.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace mgps {

// The ground materials, named after the paper's datasets.
enum class TextureFamily {
  kAsphalt,        // fine asphalt: small aggregate stones in dark binder
  kCoarseAsphalt,  // coarse asphalt: larger, higher-contrast stones
  kConcrete,       // smooth cement with pores, sand grains, large-scale mottling
  kGranite,        // polished granite tiles: dense crystal speckle, grout seams
  kCarpet,         // ordered tufts of fibres with per-tuft variation
  kTiles,          // large near-uniform ceramic tiles with grout lines (hard: few features)
  kWood,           // wood planks: low-contrast grain along the plank (hard: few features)
};

// All families in a fixed order (the order of reports and contact sheets).
std::vector<TextureFamily> AllTextureFamilies();
// "asphalt", "coarse-asphalt", "concrete", "granite", "carpet", "tiles", "wood".
std::string TextureFamilyName(TextureFamily family);
// Inverse of TextureFamilyName; throws std::invalid_argument naming the valid names.
TextureFamily ParseTextureFamily(const std::string& name);

// Ground reflectance. Implementations are immutable after construction and thread-safe.
class GroundTexture {
 public:
  virtual ~GroundTexture() = default;
  // Reflectance in [0, 1] at a world point (mm). Band-limited so that sampling at
  // >= 2 samples per 0.16 mm does not alias visibly.
  virtual float Albedo(double x_mm, double y_mm) const = 0;
  // World extent in mm where the texture is defined: [0, width) x [0, height).
  // Procedural textures are unbounded and return false.
  virtual bool Bounds(double* width_mm, double* height_mm) const {
    (void)width_mm;
    (void)height_mm;
    return false;
  }
};

// A procedural texture of the family; the same (family, seed) gives the same ground forever.
std::unique_ptr<GroundTexture> MakeGroundTexture(TextureFamily family, uint64_t seed);

// Changes of the ground between the mapping day and a test day.
struct WearOptions {
  // New thin scratches per square metre (length 5-60 mm).
  double scratches_per_m2 = 30.0;
  // Dirt stains per square metre (soft dark blotches, 2-30 mm).
  double dirt_per_m2 = 20.0;
  // Seed of the wear layer (independent of the texture seed).
  uint64_t seed = 1;
  bool Check() const;
};

// The base texture with wear drawn on top. Takes ownership of base.
std::unique_ptr<GroundTexture> MakeWornTexture(std::unique_ptr<GroundTexture> base,
                                               const WearOptions& options);

// A photograph as the ground (converted to gray, bilinear between photo pixels), bounded by the
// photo: world = photo pixel * mm_per_photo_px. Throws std::runtime_error naming the file if it
// cannot be read.
std::unique_ptr<GroundTexture> MakePhotoTexture(const std::string& path, double mm_per_photo_px);

}  // namespace mgps
