// Maps in shards, searched near a prior (docs/design.md, docs/formats.md): a map too large for
// every query to search whole is cut into square ground tiles of S metres, one `.mgpsdb` each,
// listed by a manifest; a query with a coarse position (a GPS fix, the last known pose) searches
// only the tiles within the prior's radius, and its verdict's chance model uses the area it
// actually searched (paper, "Discussion": a bigger database is slower and noisier).
//
// Tiles are aligned on map pixel (0, 0): tile (i, j) owns the core [i T, (i + 1) T) x
// [j T, (j + 1) T), T = S * 1000 / mm_per_px map px. It stores every feature within its core
// widened by a margin of half a frame diagonal on each side, so neighbouring tiles overlap by one
// frame's footprint and a query whose centre lies in a tile's core finds all its features there
// (a frame's features lie within half its diagonal of its centre).
//
// Manifest file (little endian), the common header (core/binary_io.h: magic "MGPSSHRD",
// version 1, flags, payload size, checksum), then
//   double shard_m, tile_px, margin_px, mm_per_px, int32 frame width, frame height,
//   uint8 has_geo, double latitude_deg, longitude_deg, height_m, azimuth_deg (the map's anchor),
//   uint64 map features (of the whole map, each counted once), uint32 tiles, then per tile
//     int32 i, j, double core x0, y0, x1, y1 (map px), uint32 images, features,
//     double lat[4], lon[4] (the core's corners (x0, y0), (x1, y0), (x1, y1), (x0, y1) on the
//     globe, GeographicLib local cartesian around the anchor; 0 without an anchor),
//     string file (uint32 length + bytes, relative to the manifest's folder).
// A text copy for people (MANIFEST.txt, '#' header lines naming the columns) is written beside
// it; readers use the binary one.
#pragma once

#include <array>
#include <cstdint>
#include <list>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "database/localizer.h"
#include "database/map_database.h"
#include "datasets/capture.h"

namespace mgps {

// Map pixels <-> latitude / longitude of a map with a geo anchor: the convention of
// results.csv (map x axis at azimuth_deg clockwise from north, map y axis 90 degrees clockwise
// from it), GeographicLib local cartesian around the anchor (map pixel (0, 0)).
class MapGeoFrame {
 public:
  MapGeoFrame(const GeoAnchor& anchor, double mm_per_px);
  ~MapGeoFrame();
  void LatLonOf(const Eigen::Vector2d& point_in_map, double* latitude_deg, double* longitude_deg) const;
  Eigen::Vector2d MapPointOf(double latitude_deg, double longitude_deg) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

struct ShardOptions {
  // Side of a square ground tile, metres (0 = one database, no shards).
  double shard_m = 0;
  // Tiles overlap by this many frame diagonals (1: one frame's footprint, half on each side of a
  // border, so a query centred in a tile finds its features there).
  double overlap_frames = 1.0;

  bool Check() const;
};

// One tile of a sharded map.
struct ShardTile {
  int32_t i = 0, j = 0;
  // The core, map px: the tile owns the points with x0 <= x < x1, y0 <= y < y1.
  double x0 = 0, y0 = 0, x1 = 0, y1 = 0;
  // What its database holds: map images (any feature stored) and features.
  uint32_t images = 0;
  uint32_t features = 0;
  // The core's corners on the globe (x0,y0), (x1,y0), (x1,y1), (x0,y1); zero without an anchor.
  std::array<double, 4> latitude_deg{};
  std::array<double, 4> longitude_deg{};
  // Its .mgpsdb, relative to the manifest's folder.
  std::string file;
};

struct ShardManifest {
  double shard_m = 0;
  // Tile side and the margin each tile stores beyond its core, map px.
  double tile_px = 0;
  double margin_px = 0;
  double mm_per_px = 0;
  int frame_width = 0;
  int frame_height = 0;
  std::optional<GeoAnchor> geo_anchor;
  // Features of the whole map (each once; tiles hold the overlap twice).
  uint64_t map_features = 0;
  std::vector<ShardTile> tiles;

  // Whether a point (map px) lies in the margin-widened core of tile t.
  bool InStoredRegion(const ShardTile& t, double x, double y) const;
  // The tiles whose cores the disc of radius_px around point_in_map touches, in manifest order.
  std::vector<int> TilesNear(const Eigen::Vector2d& point_in_map, double radius_px) const;
};

// A map cut into tiles: the manifest and each tile's database, in manifest order.
struct ShardSplit {
  ShardManifest manifest;
  std::vector<MapDatabase> tiles;
};
// Cuts db into tiles (ShardOptions); tiles whose core holds no feature are left out (their
// margins' features are in the neighbours that own them). Each tile's database
// has db's header, basis, scale group cuts, quantization and repeat flags (checked on the whole
// map), with only the images that have a stored feature there; its features decode to the same
// values as db's. Deterministic. Needs db's frame size and mm_per_px; throws UsageError else.
ShardSplit SplitMapDatabase(const MapDatabase& db, const ShardOptions& options);

// Writes the tiles' databases into MANIFEST_STEM.tiles/ beside the manifest, then the manifest
// and its MANIFEST.txt (each atomically; the manifest last, so it never names a missing tile),
// then removes the tile files of an earlier split that the new manifest does not name.
// Throws FileError naming the file.
void WriteShardedMap(const std::string& manifest_path, const ShardSplit& split);
void WriteShardManifest(const std::string& path, const ShardManifest& manifest);
// Throws FileError naming the file for a missing, foreign, truncated, corrupt or
// version-mismatched manifest, or contents no writer produces: a non-positive or non-finite
// scale, tile side or margin; a bad frame size or geo anchor; a tile whose core is not the grid
// cell (i, j); a tile named twice; a file name that is empty, absolute or leaves the folder.
ShardManifest ReadShardManifest(const std::string& path);
// Whether the file starts with the manifest's magic (false for a .mgpsdb, a missing file).
bool IsShardManifest(const std::string& path);
// The header of a sharded map (its first tile's database without images and features: dims,
// SIFT settings, frame size, source); throws FileError naming the manifest or the tile.
MapDatabase ReadShardedMapHeader(const std::string& manifest_path);

// The tiles' databases as one (images by path and features by image and pose counted once), in
// the order of `tiles` (sort them for a result that depends only on the set). The pose codes
// are dropped (the result is for searching, not for writing).
MapDatabase MergeShards(const std::vector<const MapDatabase*>& tiles);

// What one query searches: the union of a set of tiles, its localizer, and the ground area
// searched (the image footprints clipped to the tiles' stored regions), the area the verdict's
// chance model uses.
struct ShardSearch {
  std::vector<int> tiles;
  MapDatabase db;
  std::unique_ptr<Localizer> localizer;
  double area_m2 = 0;
  // Seconds reading the tiles, and merging them and building the indices.
  double load_seconds = 0;
  double index_seconds = 0;
};

struct ShardCacheOptions {
  // Searches (tile sets with their indices) kept between queries, least recently used dropped.
  int max_searches = 8;

  bool Check() const;
};

// The tiles of a manifest, loaded on demand and cached between queries: a query asks for the
// tiles near its prior, and gets a localizer over them. Thread-safe; a search being built blocks
// the others (the result depends only on the tile set, so which thread builds it does not
// matter).
class ShardedMap {
 public:
  // Reads the manifest (throws FileError).
  ShardedMap(const std::string& manifest_path, const LocateOptions& locate, const ShardCacheOptions& cache = {});
  const ShardManifest& manifest() const { return manifest_; }
  // The header of the first tile (frame size, SIFT settings, source ...), without features.
  const MapDatabase& header() const { return header_; }
  // The search over these tiles (sorted, distinct, at least one), loaded if not cached.
  std::shared_ptr<const ShardSearch> Search(const std::vector<int>& tiles);
  std::vector<int> AllTiles() const;
  // The localizer settings of the searches built from now on (cached ones are dropped).
  void SetLocateOptions(const LocateOptions& locate);
  // Tile loads so far (a tile read again after its search was dropped counts again), searches
  // built, and their seconds.
  size_t tile_loads() const;
  size_t searches_built() const;
  double load_seconds() const;
  double index_seconds() const;

 private:
  std::string dir_;
  ShardManifest manifest_;
  MapDatabase header_;
  LocateOptions locate_;
  ShardCacheOptions cache_;
  mutable std::mutex mutex_;
  std::list<std::shared_ptr<const ShardSearch>> cached_;  // most recently used first
  size_t tile_loads_ = 0, searches_built_ = 0;
  double load_seconds_ = 0, index_seconds_ = 0;
};

}  // namespace mgps
