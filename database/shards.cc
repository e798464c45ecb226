#include "database/shards.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <set>
#include <sstream>
#include <tuple>

#include <GeographicLib/LocalCartesian.hpp>

#include "core/binary_io.h"
#include "core/csv.h"
#include "core/error.h"
#include "core/log.h"

namespace mgps {
namespace fs = std::filesystem;
namespace {

constexpr char kManifestMagic[8] = {'M', 'G', 'P', 'S', 'S', 'H', 'R', 'D'};
constexpr uint32_t kManifestVersion = 1;
// The most tiles a manifest may list (a 10^6 m^2 site in 1 m tiles).
constexpr uint32_t kMaxTiles = 1u << 20;

using Clock = std::chrono::steady_clock;
double Since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

std::string TileFileName(int32_t i, int32_t j) { return "tile_" + std::to_string(i) + "_" + std::to_string(j) + ".mgpsdb"; }

// The tiles' folder beside a manifest: MANIFEST_STEM.tiles.
std::string TilesFolderName(const std::string& manifest_path) { return fs::path(manifest_path).stem().string() + ".tiles"; }

// Features that are the same stored feature in two tiles: same image, same decoded pose.
using FeatureKey = std::tuple<uint32_t, float, float, float, float>;

}  // namespace

struct MapGeoFrame::Impl {
  GeographicLib::LocalCartesian local;
  double azimuth_rad = 0;
  double m_per_px = 0;
  double height_m = 0;
};

MapGeoFrame::MapGeoFrame(const GeoAnchor& a, double mm_per_px) : impl_(std::make_unique<Impl>()) {
  impl_->local = GeographicLib::LocalCartesian(a.latitude_deg, a.longitude_deg, a.height_m);
  impl_->azimuth_rad = a.azimuth_deg * M_PI / 180.0;
  impl_->m_per_px = mm_per_px * 1e-3;
  impl_->height_m = a.height_m;
}

MapGeoFrame::~MapGeoFrame() = default;

void MapGeoFrame::LatLonOf(const Eigen::Vector2d& p, double* lat, double* lon) const {
  const double s = std::sin(impl_->azimuth_rad), c = std::cos(impl_->azimuth_rad);
  const double x = p.x() * impl_->m_per_px, y = p.y() * impl_->m_per_px;
  double h = 0;
  impl_->local.Reverse(x * s + y * c, x * c - y * s, 0.0, *lat, *lon, h);
}

Eigen::Vector2d MapGeoFrame::MapPointOf(double lat, double lon) const {
  double east = 0, north = 0, up = 0;
  // At the anchor's height: the map lies on the ground plane through the anchor.
  impl_->local.Forward(lat, lon, impl_->height_m, east, north, up);
  // The rotation of LatLonOf is its own inverse.
  const double s = std::sin(impl_->azimuth_rad), c = std::cos(impl_->azimuth_rad);
  return Eigen::Vector2d(east * s + north * c, east * c - north * s) / impl_->m_per_px;
}

bool ShardOptions::Check() const {
  auto fail = [](const char* what) {
    std::cerr << "build-db: " << what << "\n";
    return false;
  };
  if (!(shard_m >= 0 && shard_m <= 1e5)) return fail("shard_m must be in [0, 1e5] metres (0 = no shards)");
  if (!(overlap_frames >= 0 && overlap_frames <= 100)) return fail("shard overlap must be in [0, 100] frame diagonals");
  return true;
}

bool ShardCacheOptions::Check() const {
  if (max_searches < 1) {
    std::cerr << "locate: shard cache must hold at least 1 search\n";
    return false;
  }
  return true;
}

bool ShardManifest::InStoredRegion(const ShardTile& t, double x, double y) const {
  return x >= t.x0 - margin_px && x < t.x1 + margin_px && y >= t.y0 - margin_px && y < t.y1 + margin_px;
}

std::vector<int> ShardManifest::TilesNear(const Eigen::Vector2d& p, double radius_px) const {
  std::vector<int> out;
  for (size_t k = 0; k < tiles.size(); ++k) {
    const ShardTile& t = tiles[k];
    // Distance from the point to the core rectangle.
    const double dx = std::max({t.x0 - p.x(), 0.0, p.x() - t.x1});
    const double dy = std::max({t.y0 - p.y(), 0.0, p.y() - t.y1});
    if (dx * dx + dy * dy <= radius_px * radius_px) out.push_back(static_cast<int>(k));
  }
  return out;
}

ShardSplit SplitMapDatabase(const MapDatabase& db, const ShardOptions& options) {
  if (!options.Check() || !(options.shard_m > 0)) throw UsageError("build-db: invalid shard options (see message above)");
  if (db.frame_width <= 0 || db.frame_height <= 0)
    throw UsageError("build-db: --shard-m needs the map's frame size (the database records none)");
  ShardSplit split;
  ShardManifest& m = split.manifest;
  m.shard_m = options.shard_m;
  m.mm_per_px = db.mm_per_px;
  m.tile_px = options.shard_m * 1000.0 / db.mm_per_px;
  m.margin_px = 0.5 * options.overlap_frames * std::hypot(db.frame_width, db.frame_height);
  m.frame_width = db.frame_width;
  m.frame_height = db.frame_height;
  m.geo_anchor = db.geo_anchor;
  m.map_features = db.features.size();
  if (!(m.tile_px >= 1)) throw UsageError("build-db: --shard-m is less than a map pixel");
  // Each feature goes to every tile whose stored region holds it.
  std::map<std::pair<int32_t, int32_t>, std::vector<uint32_t>> members;
  const double t = m.tile_px;
  for (uint32_t k = 0; k < db.features.size(); ++k) {
    const DatabaseFeature& f = db.features[k];
    const int64_t i0 = static_cast<int64_t>(std::floor((f.x - m.margin_px) / t)) - 1;
    const int64_t i1 = static_cast<int64_t>(std::floor((f.x + m.margin_px) / t)) + 1;
    const int64_t j0 = static_cast<int64_t>(std::floor((f.y - m.margin_px) / t)) - 1;
    const int64_t j1 = static_cast<int64_t>(std::floor((f.y + m.margin_px) / t)) + 1;
    for (int64_t j = j0; j <= j1; ++j)
      for (int64_t i = i0; i <= i1; ++i) {
        ShardTile probe;
        probe.x0 = i * t, probe.x1 = (i + 1) * t, probe.y0 = j * t, probe.y1 = (j + 1) * t;
        if (m.InStoredRegion(probe, f.x, f.y))
          members[{static_cast<int32_t>(j), static_cast<int32_t>(i)}].push_back(k);  // row-major order
      }
  }
  std::unique_ptr<MapGeoFrame> geo;
  if (db.geo_anchor) geo = std::make_unique<MapGeoFrame>(*db.geo_anchor, db.mm_per_px);
  const bool codes = db.pose_codes.x.size() == db.features.size();
  for (const auto& [key, keep] : members) {
    ShardTile tile;
    tile.j = key.first;
    tile.i = key.second;
    tile.x0 = tile.i * t, tile.x1 = (tile.i + 1) * t, tile.y0 = tile.j * t, tile.y1 = (tile.j + 1) * t;
    // A tile whose core holds no feature only repeats its neighbours' margins: left out.
    bool core = false;
    for (uint32_t k : keep) {
      const DatabaseFeature& f = db.features[k];
      core |= f.x >= tile.x0 && f.x < tile.x1 && f.y >= tile.y0 && f.y < tile.y1;
    }
    if (!core) continue;
    tile.file = TileFileName(tile.i, tile.j);
    if (geo) {
      const Eigen::Vector2d corners[4] = {{tile.x0, tile.y0}, {tile.x1, tile.y0}, {tile.x1, tile.y1}, {tile.x0, tile.y1}};
      for (int c = 0; c < 4; ++c) geo->LatLonOf(corners[c], &tile.latitude_deg[c], &tile.longitude_deg[c]);
    }
    // The tile's database: db's header, the kept features in db's (group, image) order, the
    // images they use renumbered in db's order.
    MapDatabase s;
    s.dims = db.dims;
    s.encoding = db.encoding;
    s.features_per_image = db.features_per_image;
    s.seed = db.seed;
    s.frame_width = db.frame_width;
    s.frame_height = db.frame_height;
    s.mm_per_px = db.mm_per_px;
    s.geo_anchor = db.geo_anchor;
    s.name = db.name + " tile " + std::to_string(tile.i) + "," + std::to_string(tile.j);
    s.texture = db.texture;
    s.source = db.source;
    s.sift = db.sift;
    s.basis = db.basis;
    s.group_cuts = db.group_cuts;
    s.quant_offset = db.quant_offset;
    s.quant_step = db.quant_step;
    std::vector<int64_t> image_index(db.images.size(), -1);
    for (uint32_t k : keep) image_index[db.features[k].image] = 0;
    for (size_t im = 0; im < db.images.size(); ++im)
      if (image_index[im] == 0) {
        image_index[im] = static_cast<int64_t>(s.images.size());
        s.images.push_back(db.images[im]);
      }
    s.group_begin.assign(db.num_groups() + 1, 0);
    s.descriptors = cv::Mat(static_cast<int>(keep.size()), db.dims, CV_32F);
    if (codes) {
      const MapDatabase::PoseCodes& c = db.pose_codes;
      s.pose_codes.origin_x = c.origin_x, s.pose_codes.origin_y = c.origin_y, s.pose_codes.step_px = c.step_px;
      s.pose_codes.log_scale_origin = c.log_scale_origin, s.pose_codes.log_scale_step = c.log_scale_step;
    }
    size_t g = 0;
    for (uint32_t k : keep) {
      while (k >= db.group_begin[g + 1]) ++g;
      ++s.group_begin[g + 1];
      DatabaseFeature f = db.features[k];
      f.image = static_cast<uint32_t>(image_index[f.image]);
      db.descriptors.row(static_cast<int>(k)).copyTo(s.descriptors.row(static_cast<int>(s.features.size())));
      s.features.push_back(f);
      if (!db.repeated.empty()) s.repeated.push_back(db.repeated[k]);
      if (codes) {
        s.pose_codes.x.push_back(db.pose_codes.x[k]);
        s.pose_codes.y.push_back(db.pose_codes.y[k]);
        s.pose_codes.angle.push_back(db.pose_codes.angle[k]);
        s.pose_codes.scale.push_back(db.pose_codes.scale[k]);
      }
    }
    for (int q = 0; q < db.num_groups(); ++q) s.group_begin[q + 1] += s.group_begin[q];
    tile.images = static_cast<uint32_t>(s.images.size());
    tile.features = static_cast<uint32_t>(s.features.size());
    m.tiles.push_back(tile);
    split.tiles.push_back(std::move(s));
  }
  return split;
}

void WriteShardManifest(const std::string& path, const ShardManifest& m) {
  ByteWriter w;
  for (double v : {m.shard_m, m.tile_px, m.margin_px, m.mm_per_px}) w.Put<double>(v);
  w.Put<int32_t>(m.frame_width);
  w.Put<int32_t>(m.frame_height);
  w.Put<uint8_t>(m.geo_anchor ? 1 : 0);
  const GeoAnchor geo = m.geo_anchor.value_or(GeoAnchor());
  for (double v : {geo.latitude_deg, geo.longitude_deg, geo.height_m, geo.azimuth_deg}) w.Put<double>(v);
  w.Put<uint64_t>(m.map_features);
  w.Put<uint32_t>(static_cast<uint32_t>(m.tiles.size()));
  for (const ShardTile& t : m.tiles) {
    w.Put<int32_t>(t.i);
    w.Put<int32_t>(t.j);
    for (double v : {t.x0, t.y0, t.x1, t.y1}) w.Put<double>(v);
    w.Put<uint32_t>(t.images);
    w.Put<uint32_t>(t.features);
    for (double v : t.latitude_deg) w.Put<double>(v);
    for (double v : t.longitude_deg) w.Put<double>(v);
    w.PutString(t.file);
  }
  WriteBinaryFile(path, kManifestMagic, kManifestVersion, w.bytes());
}

ShardManifest ReadShardManifest(const std::string& path) {
  const std::string payload = ReadBinaryFile(path, kManifestMagic, kManifestVersion, kManifestVersion);
  ByteReader r(path, payload.data(), payload.size());
  ShardManifest m;
  m.shard_m = r.Get<double>();
  m.tile_px = r.Get<double>();
  m.margin_px = r.Get<double>();
  m.mm_per_px = r.Get<double>();
  if (!(m.mm_per_px > 0 && m.mm_per_px < 1e6)) throw FileError(path, "bad mm_per_px");
  if (!(m.shard_m > 0 && m.shard_m <= 1e5)) throw FileError(path, "bad shard size (must be in (0, 1e5] m)");
  if (!(std::abs(m.tile_px - m.shard_m * 1000.0 / m.mm_per_px) <= 1e-6 * m.tile_px))
    throw FileError(path, "tile side does not match the shard size and mm_per_px");
  if (!(m.margin_px >= 0 && m.margin_px <= kMaxCoordinatePx)) throw FileError(path, "bad tile margin");
  m.frame_width = r.Get<int32_t>();
  m.frame_height = r.Get<int32_t>();
  if (m.frame_width <= 0 || m.frame_height <= 0 || m.frame_width > 1000000 || m.frame_height > 1000000)
    throw FileError(path, "bad frame size " + std::to_string(m.frame_width) + " x " + std::to_string(m.frame_height));
  const uint8_t has_geo = r.Get<uint8_t>();
  GeoAnchor geo;
  for (double* v : {&geo.latitude_deg, &geo.longitude_deg, &geo.height_m, &geo.azimuth_deg}) *v = r.Get<double>();
  if (has_geo > 1) throw FileError(path, "bad geo anchor flag " + std::to_string(has_geo));
  if (has_geo) {
    const std::string problem = GeoAnchorProblem(geo);
    if (!problem.empty()) throw FileError(path, "geo anchor " + problem);
    m.geo_anchor = geo;
  }
  m.map_features = r.Get<uint64_t>();
  const uint32_t n = r.Get<uint32_t>();
  // A tile takes at least 108 bytes: reject absurd counts before allocating.
  if (n > kMaxTiles || n > r.remaining() / 108) throw FileError(path, "tile count does not fit the file (truncated or corrupt)");
  std::set<std::pair<int32_t, int32_t>> seen;
  for (uint32_t k = 0; k < n; ++k) {
    ShardTile t;
    t.i = r.Get<int32_t>();
    t.j = r.Get<int32_t>();
    for (double* v : {&t.x0, &t.y0, &t.x1, &t.y1}) *v = r.Get<double>();
    t.images = r.Get<uint32_t>();
    t.features = r.Get<uint32_t>();
    for (double& v : t.latitude_deg) v = r.Get<double>();
    for (double& v : t.longitude_deg) v = r.Get<double>();
    t.file = r.GetString();
    const std::string which = "tile " + std::to_string(k) + " (" + std::to_string(t.i) + "," + std::to_string(t.j) + ")";
    const double eps = 1e-6 * m.tile_px;
    if (!(std::abs(t.x0 - t.i * m.tile_px) <= eps && std::abs(t.x1 - (t.i + 1.0) * m.tile_px) <= eps &&
          std::abs(t.y0 - t.j * m.tile_px) <= eps && std::abs(t.y1 - (t.j + 1.0) * m.tile_px) <= eps &&
          std::abs(t.x1) <= kMaxCoordinatePx && std::abs(t.y1) <= kMaxCoordinatePx))
      throw FileError(path, which + ": core bounds are not its grid cell");
    for (int c = 0; c < 4; ++c)
      if (!(std::abs(t.latitude_deg[c]) <= 90 && std::abs(t.longitude_deg[c]) <= 360))
        throw FileError(path, which + ": corner latitude / longitude out of range");
    if (!seen.insert({t.i, t.j}).second) throw FileError(path, which + " is listed twice");
    const fs::path f(t.file);
    if (t.file.empty() || f.is_absolute() || t.file.find("..") != std::string::npos || t.file.find('\0') != std::string::npos)
      throw FileError(path, which + ": file name '" + t.file + "' must be relative, within the manifest's folder");
    m.tiles.push_back(t);
  }
  if (r.remaining() != 0) throw FileError(path, "trailing bytes after the tiles");
  return m;
}

bool IsShardManifest(const std::string& path) {
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) return false;
  std::ifstream in(path, std::ios::binary);
  char magic[8] = {};
  in.read(magic, 8);
  return in.gcount() == 8 && std::memcmp(magic, kManifestMagic, 8) == 0;
}

void WriteShardedMap(const std::string& manifest_path, const ShardSplit& split) {
  CV_Assert(split.tiles.size() == split.manifest.tiles.size());
  const fs::path dir = fs::path(manifest_path).parent_path();
  const std::string folder = TilesFolderName(manifest_path);
  ShardManifest m = split.manifest;
  for (size_t k = 0; k < split.tiles.size(); ++k) {
    m.tiles[k].file = folder + "/" + split.manifest.tiles[k].file;
    WriteMapDatabase((dir / m.tiles[k].file).string(), split.tiles[k]);
  }
  std::ostringstream text;
  text << "# mgps sharded map: " << m.tiles.size() << " tiles of " << FormatFixed(m.shard_m, 3) << " m ("
       << FormatFixed(m.tile_px, 3) << " map px at " << FormatFixed(m.mm_per_px, 5) << " mm/px), margin "
       << FormatFixed(m.margin_px, 3) << " px beyond each core, " << m.map_features << " map features\n";
  if (m.geo_anchor)
    text << "# geo anchor " << FormatFixed(m.geo_anchor->latitude_deg, 9) << " " << FormatFixed(m.geo_anchor->longitude_deg, 9)
         << " height " << FormatFixed(m.geo_anchor->height_m, 3) << " m azimuth " << FormatFixed(m.geo_anchor->azimuth_deg, 6)
         << " deg\n";
  text << "# i,j,x0_px,y0_px,x1_px,y1_px,images,features,lat_min,lat_max,lon_min,lon_max,file\n";
  for (const ShardTile& t : m.tiles) {
    const auto [lat0, lat1] = std::minmax_element(t.latitude_deg.begin(), t.latitude_deg.end());
    const auto [lon0, lon1] = std::minmax_element(t.longitude_deg.begin(), t.longitude_deg.end());
    text << t.i << "," << t.j << "," << FormatFixed(t.x0, 3) << "," << FormatFixed(t.y0, 3) << "," << FormatFixed(t.x1, 3)
         << "," << FormatFixed(t.y1, 3) << "," << t.images << "," << t.features;
    if (m.geo_anchor)
      text << "," << FormatFixed(*lat0, 9) << "," << FormatFixed(*lat1, 9) << "," << FormatFixed(*lon0, 9) << ","
           << FormatFixed(*lon1, 9);
    else
      text << ",,,,";
    text << "," << CsvQuote(t.file) << "\n";
  }
  WriteFileAtomic((dir / (fs::path(manifest_path).stem().string() + ".txt")).string(), text.str());
  WriteShardManifest(manifest_path, m);
  // Tiles of an earlier split (another tile size) that the manifest no longer names.
  std::set<std::string> named;
  for (const ShardTile& t : m.tiles) named.insert(fs::path(t.file).filename().string());
  std::error_code ec;
  for (const fs::directory_entry& e : fs::directory_iterator(dir / folder, ec)) {
    const std::string name = e.path().filename().string();
    if (name.rfind("tile_", 0) == 0 && e.path().extension() == ".mgpsdb" && !named.count(name)) fs::remove(e.path(), ec);
  }
}

MapDatabase MergeShards(const std::vector<const MapDatabase*>& tiles) {
  CV_Assert(!tiles.empty());
  const MapDatabase& first = *tiles[0];
  MapDatabase out;
  out.dims = first.dims;
  out.encoding = first.encoding;
  out.features_per_image = first.features_per_image;
  out.seed = first.seed;
  out.frame_width = first.frame_width;
  out.frame_height = first.frame_height;
  out.mm_per_px = first.mm_per_px;
  out.geo_anchor = first.geo_anchor;
  out.name = first.name;
  out.texture = first.texture;
  out.source = first.source;
  out.sift = first.sift;
  out.basis = first.basis;
  out.group_cuts = first.group_cuts;
  out.quant_offset = first.quant_offset;
  out.quant_step = first.quant_step;
  const int groups = first.num_groups();
  bool repeats = true;
  for (const MapDatabase* t : tiles) {
    if (t->dims != first.dims || t->group_cuts != first.group_cuts || t->basis.input_dim() != first.basis.input_dim())
      throw UsageError("locate: the tiles of a sharded map differ in dimensions or scale groups");
    repeats &= !t->repeated.empty();
  }
  std::map<std::string, uint32_t> image_of_path;
  std::vector<std::vector<uint32_t>> image_map(tiles.size());
  for (size_t k = 0; k < tiles.size(); ++k)
    for (const DatabaseImage& im : tiles[k]->images) {
      auto it = image_of_path.emplace(im.path, static_cast<uint32_t>(out.images.size()));
      if (it.second) out.images.push_back(im);
      image_map[k].push_back(it.first->second);
    }
  std::set<FeatureKey> seen;
  std::vector<std::pair<size_t, int>> rows;  // (tile, row) of each kept feature
  out.group_begin.assign(groups + 1, 0);
  for (int g = 0; g < groups; ++g) {
    for (size_t k = 0; k < tiles.size(); ++k) {
      const MapDatabase& t = *tiles[k];
      for (uint32_t r = t.group_begin[g]; r < t.group_begin[g + 1]; ++r) {
        DatabaseFeature f = t.features[r];
        f.image = image_map[k][f.image];
        if (!seen.insert(FeatureKey{f.image, f.x, f.y, f.angle, f.scale}).second) continue;
        out.features.push_back(f);
        if (repeats) out.repeated.push_back(t.repeated[r]);
        rows.emplace_back(k, static_cast<int>(r));
      }
    }
    out.group_begin[g + 1] = static_cast<uint32_t>(out.features.size());
  }
  out.descriptors = cv::Mat(static_cast<int>(rows.size()), out.dims, CV_32F);
  for (size_t r = 0; r < rows.size(); ++r)
    tiles[rows[r].first]->descriptors.row(rows[r].second).copyTo(out.descriptors.row(static_cast<int>(r)));
  return out;
}

ShardedMap::ShardedMap(const std::string& manifest_path, const LocateOptions& locate, const ShardCacheOptions& cache)
    : dir_(fs::path(manifest_path).parent_path().string()),
      manifest_(ReadShardManifest(manifest_path)),
      header_(ReadShardedMapHeader(manifest_path)),
      locate_(locate),
      cache_(cache) {
  if (!cache_.Check()) throw UsageError("locate: invalid shard cache options (see message above)");
}

MapDatabase ReadShardedMapHeader(const std::string& manifest_path) {
  const ShardManifest m = ReadShardManifest(manifest_path);
  if (m.tiles.empty()) throw FileError(manifest_path, "lists no tiles");
  const std::string first = (fs::path(manifest_path).parent_path() / m.tiles[0].file).string();
  MapDatabase header = ReadMapDatabase(first);
  header.features.clear();
  header.descriptors = cv::Mat();
  header.images.clear();
  header.repeated.clear();
  header.pose_codes = MapDatabase::PoseCodes();
  header.group_begin.assign(header.num_groups() + 1, 0);
  if (std::abs(header.mm_per_px - m.mm_per_px) > 1e-9 * m.mm_per_px)
    throw FileError(first, "has another mm_per_px than its manifest " + manifest_path);
  return header;
}

void ShardedMap::SetLocateOptions(const LocateOptions& locate) {
  if (!locate.Check()) throw UsageError("locate: invalid options (see message above)");
  std::lock_guard<std::mutex> lock(mutex_);
  locate_ = locate;
  cached_.clear();
}

std::vector<int> ShardedMap::AllTiles() const {
  std::vector<int> all(manifest_.tiles.size());
  for (size_t k = 0; k < all.size(); ++k) all[k] = static_cast<int>(k);
  return all;
}

std::shared_ptr<const ShardSearch> ShardedMap::Search(const std::vector<int>& tiles) {
  CV_Assert(!tiles.empty() && std::is_sorted(tiles.begin(), tiles.end()));
  std::lock_guard<std::mutex> lock(mutex_);
  for (auto it = cached_.begin(); it != cached_.end(); ++it) {
    if ((*it)->tiles != tiles) continue;
    std::shared_ptr<const ShardSearch> hit = *it;
    cached_.erase(it);
    cached_.push_front(hit);
    return hit;
  }
  auto search = std::make_shared<ShardSearch>();
  search->tiles = tiles;
  auto t0 = Clock::now();
  std::vector<MapDatabase> loaded;
  loaded.reserve(tiles.size());
  for (int k : tiles) {
    CV_Assert(k >= 0 && k < static_cast<int>(manifest_.tiles.size()));
    const std::string file = (fs::path(dir_) / manifest_.tiles[k].file).string();
    loaded.push_back(ReadMapDatabase(file));
    if (loaded.back().dims != header_.dims || loaded.back().group_cuts != header_.group_cuts)
      throw FileError(file, "is not a tile of the same map as " + manifest_.tiles[0].file);
  }
  search->load_seconds = Since(t0);
  t0 = Clock::now();
  std::vector<const MapDatabase*> parts;
  for (const MapDatabase& d : loaded) parts.push_back(&d);
  search->db = MergeShards(parts);
  loaded.clear();
  // The ground searched: the merged images' footprints within the tiles' stored regions.
  // A cell centre (x, y) lies only in the stored regions of the tiles (i, j) with
  // floor((x - margin) / T) <= i <= floor((x + margin) / T), j alike: look those up rather than
  // test every tile searched.
  const ShardManifest& m = manifest_;
  std::map<std::pair<int32_t, int32_t>, int> searched;
  for (int k : tiles) searched[{m.tiles[k].i, m.tiles[k].j}] = k;
  search->area_m2 = search->db.CoveredAreaM2([&](double x, double y) {
    const int64_t i0 = static_cast<int64_t>(std::floor((x - m.margin_px) / m.tile_px));
    const int64_t i1 = static_cast<int64_t>(std::floor((x + m.margin_px) / m.tile_px));
    const int64_t j0 = static_cast<int64_t>(std::floor((y - m.margin_px) / m.tile_px));
    const int64_t j1 = static_cast<int64_t>(std::floor((y + m.margin_px) / m.tile_px));
    for (int64_t j = j0 - 1; j <= j1 + 1; ++j)  // one more each side: rounding at a border
      for (int64_t i = i0 - 1; i <= i1 + 1; ++i) {
        const auto it = searched.find({static_cast<int32_t>(i), static_cast<int32_t>(j)});
        if (it != searched.end() && m.InStoredRegion(m.tiles[it->second], x, y)) return true;
      }
    return false;
  });
  search->localizer = std::make_unique<Localizer>(search->db, locate_, search->area_m2);
  search->index_seconds = Since(t0);
  tile_loads_ += tiles.size();
  ++searches_built_;
  load_seconds_ += search->load_seconds;
  index_seconds_ += search->index_seconds;
  cached_.push_front(search);
  while (static_cast<int>(cached_.size()) > cache_.max_searches) cached_.pop_back();
  return search;
}

size_t ShardedMap::tile_loads() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return tile_loads_;
}
size_t ShardedMap::searches_built() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return searches_built_;
}
double ShardedMap::load_seconds() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return load_seconds_;
}
double ShardedMap::index_seconds() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return index_seconds_;
}

}  // namespace mgps
