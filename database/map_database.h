// The localization database (paper, "Database Construction"): for every map image a seeded
// random sample of its SIFT features, projected onto k principal components, each stored with
// its pose in the map; features split into scale groups cut at scale quantiles.
//
// `.mgpsdb` file: the common header (magic "MGPSMPDB", version 6; versions 1 to 5 are read
// too), then
// (little endian)
//   uint32 dims k, uint32 encoding (0 = float32, 1 = uint8), uint32 images, uint32 features,
//   uint32 scale groups G, uint32 features_per_image, uint64 seed,
//   int32 frame width, int32 frame height, double mm_per_px,
//   uint8 has_geo, double latitude_deg, longitude_deg, height_m, azimuth_deg,
//   string name, string texture, string source (each uint32 length + bytes),
//   version 2: uint8 has_sift, double downscale, int32 max_features, int32 octave_layers,
//     double contrast_threshold, min_features_per_mpx, adaptive_fill, min_contrast_threshold,
//     edge_threshold, sigma (the SIFT settings of the features),
//   version 4: int32 keypoint_grid (of the SIFT settings; 0 when read from older files),
//   version 6: int32 first_octave, int32 octaves (of the SIFT settings; -1 and 0, OpenCV's SIFT,
//     when read from older files),
//   float mean[D], float components[k][D] with uint32 D first (the projection used to build it,
//     so `locate` always projects queries with the same basis),
//   float group_cuts[G - 1] (scale upper bounds of groups 0..G-2), uint32 group_begin[G + 1],
//   images x {string path, double x, y, theta, scale}                 (map_from_frame, px)
//   versions 1 to 4: features x {float x, y, angle, scale, uint32 image} (map_from_feature, px)
//   version 5 (compact poses, 7 bytes a feature): double origin_x, origin_y, step_px,
//     log_scale_origin, log_scale_step; uint16 counts[G][images] (the features of image i in
//     group g: within a group features are ordered by image, so the image index is implied);
//     features x {uint16 x, y, angle; uint8 scale}, frame-relative: frame px = origin + step_px
//     * code, angle = code * 2 pi / 65536 - pi, ln(diameter) = log_scale_origin +
//     log_scale_step * code; map_from_feature = images[i].map_from_frame * frame_from_feature,
//   version 3: uint8 repeats_checked; when 1, uint8 bits[ceil(features / 8)]: bit i % 8 of
//     byte i / 8 is set when feature i lies on a pattern the map holds twice (repeats.h),
//   encoding 1: float offset[k], float step[k]; descriptors features x k uint8 (v = offset+step*q)
//   encoding 0: descriptors features x k float32.
// Features are ordered by scale group: group g owns [group_begin[g], group_begin[g + 1]).
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/features.h"
#include "core/progress.h"
#include "core/rigid2.h"
#include "database/pca.h"
#include "database/persistence.h"
#include "datasets/capture.h"

namespace mgps {

enum class DescriptorEncoding : uint32_t { kFloat32 = 0, kUint8 = 1 };
// "float32" / "uint8"; ParseDescriptorEncoding throws UsageError for anything else.
std::string DescriptorEncodingName(DescriptorEncoding e);
DescriptorEncoding ParseDescriptorEncoding(const std::string& name);

// A map image: where its file is and where it lies in the map.
struct DatabaseImage {
  // As given to the builder (relative to the capture or dataset root).
  std::string path;
  // map_from_frame; scale is 1 except for ground truth with height jitter.
  Sim2 map_from_frame;
};

// One stored feature: map_from_feature = map_from_frame * frame_from_feature.
struct DatabaseFeature {
  float x = 0;      // map px
  float y = 0;      // map px
  float angle = 0;  // radians in the map frame
  float scale = 0;  // diameter in map px (= keypoint scale at native resolution)
  uint32_t image = 0;
};

struct MapDatabase {
  // Projected dimension k.
  int dims = 16;
  // How descriptors are stored in the file (in memory they are always float).
  DescriptorEncoding encoding = DescriptorEncoding::kFloat32;
  int features_per_image = 50;
  uint64_t seed = 7;
  // Frame size of the map images, px (0 if unknown).
  int frame_width = 0;
  int frame_height = 0;
  double mm_per_px = 0.16;
  std::optional<GeoAnchor> geo_anchor;
  std::string name;
  std::string texture;
  // Where the poses came from ("truth", "poses.csv", "microgps database.txt").
  std::string source;
  // The SIFT settings of its features (queries must be extracted alike); unknown for version 1
  // files.
  std::optional<SiftOptions> sift;
  // The projection (truncated to dims).
  PcaBasis basis;
  // Upper scale bound of groups 0..G-2 (group G-1 is open-ended).
  std::vector<float> group_cuts;
  // G + 1 offsets into features.
  std::vector<uint32_t> group_begin;
  std::vector<DatabaseImage> images;
  std::vector<DatabaseFeature> features;
  // features.size() x dims, CV_32F (decoded when stored as uint8).
  cv::Mat descriptors;
  // uint8 decoding: value = offset[d] + step[d] * q (empty for float32).
  std::vector<float> quant_offset;
  std::vector<float> quant_step;
  // Per feature: nonzero where the map holds the feature's pattern twice (repeats.h); empty
  // when unchecked (files before version 3). The file stores one bit per feature.
  std::vector<uint8_t> repeated;
  // The compact frame-relative codes of `features` (version 5) and their quantization; empty
  // for a database built in code from map poses or read from an older file, in which case the
  // writer derives them. When present, `features` are their decoding (so a freshly built
  // database answers exactly as the file it writes); code that changes features clears them.
  struct PoseCodes {
    double origin_x = 0, origin_y = 0, step_px = 1;
    double log_scale_origin = 0, log_scale_step = 1;
    std::vector<uint16_t> x, y, angle;
    std::vector<uint8_t> scale;
  } pose_codes;

  int num_groups() const { return static_cast<int>(group_begin.size()) - 1; }
  // The group whose scale range holds s.
  int GroupOfScale(float s) const;
  // Bounding box of the stored features in map px: min x, min y, max x, max y.
  void Bounds(double* x0, double* y0, double* x1, double* y1) const;
  // Frames' area union estimate in square metres: the number of 50 mm cells holding features.
  double CoveredAreaM2() const;
  // The same over the cells whose centre (map px) `keep` accepts (e.g. a shard's region).
  double CoveredAreaM2(const std::function<bool(double x, double y)>& keep) const;
};

struct BuildDbOptions {
  // Features kept per map image (the paper: 50); 0 = as many as bytes_per_image holds.
  int features_per_image = 0;
  // The per-image storage budget that sets the feature count when features_per_image is 0:
  // 4 KiB, what the paper's 50 features of 16 float32 dims and their poses take. An image
  // costs 2 bytes per scale group (its feature counts) and a feature its compact pose (7 bytes)
  // and its descriptor (dims bytes as uint8, 4 dims as float32), so with 10 groups the budget
  // holds 271 uint8 features of 8 dims, 177 of 16, 57 float32 ones of 16.
  int bytes_per_image = 4096;
  // How they are chosen: "random" (the paper: a seeded uniform sample), "strongest" (by detector
  // response, spread over a 4 x 4 grid of the frame) or "persistent" (those the overlapping map
  // images detect again first, then by response, spread the same way; persistence.h).
  std::string sampling = "random";
  // What "persistent" counts as a redetection.
  PersistenceOptions persistence;
  // PCA dimensions kept (paper: 8 or 16).
  int dims = 16;
  // Scale groups cut at scale quantiles (paper: 10).
  int scale_groups = 10;
  // Descriptor storage in the file: uint8 (per-dimension 8-bit quantization) or float32. At
  // the same bytes uint8 stores about 3 times the features, which localize more (docs).
  std::string encoding = "uint8";
  // Seed of the per-image feature sampling.
  uint64_t seed = 7;
  // Threads over map images (0 = all).
  int threads = 0;
  // SIFT settings where features are extracted here (no WORK/features file).
  SiftOptions sift;

  bool Check() const;
  // features_per_image, or what bytes_per_image holds (at least 1).
  int FeaturesPerImage() const;
};

// One map image to put in the database; `features` (ideal pixels of the frame) are loaded by
// the callback so that only the samples stay in memory.
struct DatabaseSource {
  std::string path;
  Sim2 map_from_frame;
};
using FeatureLoader = std::function<FeatureSet(size_t source_index)>;

// Samples, projects and groups the features of every source. Deterministic for the options
// (independent of threads). basis must have input dim of the features and >= dims components.
MapDatabase BuildMapDatabase(const std::vector<DatabaseSource>& sources, const FeatureLoader& load,
                             const PcaBasis& basis, const BuildDbOptions& options,
                             const ProgressCallback& progress = nullptr);

// Writes atomically; throws FileError naming the file.
void WriteMapDatabase(const std::string& path, const MapDatabase& db);
// Throws FileError naming the file for a missing, foreign, truncated, corrupt or
// version-mismatched file (header flags must be 0), or contents a valid checksum may still hold
// that no writer produces: inconsistent counts; group_begin not starting at 0, not monotone or
// not ending at the feature count; group cuts non-finite or decreasing; a feature's image index
// >= images (versions 1 to 4) or image feature counts that do not add up to their groups; a
// pose quantization that is not finite, not positive or beyond the coordinate bounds; a non-finite basis, quantization or descriptor value or one beyond 1e6; a
// quantization step <= 0; an image or feature pose non-finite or beyond kMaxCoordinatePx
// (core/csv.h); an image scale outside (0, 100]; a feature scale <= 0; a bad mm_per_px, frame
// size or geo anchor.
MapDatabase ReadMapDatabase(const std::string& path);


}  // namespace mgps
