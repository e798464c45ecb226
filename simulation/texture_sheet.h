// Rasterising a ground texture: camera-like patches and the contact sheet of all families.
#pragma once

#include <cstdint>

#include <opencv2/core.hpp>

#include "simulation/texture.h"

namespace mgps {

// An 8-bit gray image of the ground, axis-aligned with the world: pixel (col i, row j) covers
// the square [x0 + i*s, x0 + (i+1)*s) x [y0 + j*s, y0 + (j+1)*s), s = mm_per_px, so its centre
// is at (x0 + (i + 0.5)*s, y0 + (j + 0.5)*s). The pixel is the mean albedo of supersample x
// supersample sub-samples at the centres of an even sub-grid of that square (a box filter, the
// pixel's footprint), times 255, rounded. supersample >= 1; throws std::invalid_argument
// otherwise or when the size is not positive.
cv::Mat RenderTexturePatch(const GroundTexture& texture, double x0_mm, double y0_mm, int width_px,
                           int height_px, double mm_per_px, int supersample);

// For docs: one tile_px x tile_px patch of every family (seed `seed`), rendered with 2x2
// supersampling, laid out four to a row in AllTextureFamilies() order on a white sheet, each
// with its family name and width in mm printed under it. Each patch has the world origin a
// third of the way in, where the tile, grout and plank grids of the families have a seam, so
// the sheet shows them. Throws std::invalid_argument on a non-positive size or scale.
cv::Mat RenderContactSheet(uint64_t seed, int tile_px, double mm_per_px);

}  // namespace mgps
