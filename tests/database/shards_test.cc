// Maps in shards (database/shards.h): the split covers every feature with the overlap, the
// manifest round-trips and corrupt or truncated ones are refused, and `locate` near a prior
// searches only the tiles within its radius, finds a query near a tile border, and without a
// prior searches every tile.
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <random>
#include <set>
#include <tuple>

#include <gtest/gtest.h>

#include "core/binary_io.h"
#include "core/error.h"
#include "core/log.h"
#include "database/map_database.h"
#include "database/pca.h"
#include "database/results_file.h"
#include "database/shards.h"
#include "database/stages.h"
#include "tests/database/random_features.h"
#include "tests/database/small_map.h"
#include "tests/test_util.h"

namespace mgps {
namespace {
namespace fs = std::filesystem;
using ::mgps::testing::ExpectRejected;

cv::Mat RandomDescriptors(int n, uint64_t seed) { return ::mgps::testing::RandomUnitDescriptors(n, seed, 5, 3.0f); }

// A 5 x 4 grid of fake 640 x 512 map images, 400 px apart, 60 features each, georeferenced.
MapDatabase GridDatabase() {
  const PcaBasis basis = TrainPca(RandomDescriptors(400, 1), 16);
  std::vector<DatabaseSource> sources;
  for (int j = 0; j < 4; ++j)
    for (int i = 0; i < 5; ++i)
      sources.push_back({"frames/f" + std::to_string(j) + "_" + std::to_string(i) + ".png",
                         Sim2(1.0, 0.2 * i - 0.3 * j, Eigen::Vector2d(400.0 * i - 200, 400.0 * j - 150))});
  BuildDbOptions o;
  o.features_per_image = 60;
  o.dims = 16;
  o.threads = 2;
  MapDatabase db = ::mgps::testing::FakeMapDatabase(sources, 60, 5, basis, o);
  db.mm_per_px = 0.16;
  db.name = "grid";
  db.geo_anchor = GeoAnchor{40.35, -74.65, 30.0, 12.5};
  db.repeated.assign(db.features.size(), 0);
  for (size_t k = 0; k < db.features.size(); k += 7) db.repeated[k] = 1;
  return db;
}

using Key = std::tuple<std::string, float, float, float, float>;
Key KeyOf(const MapDatabase& db, const DatabaseFeature& f) { return {db.images[f.image].path, f.x, f.y, f.angle, f.scale}; }

TEST(ShardSplit, EveryFeatureIsInEachTileWhoseRegionHoldsItAndNowhereElse) {
  const MapDatabase db = GridDatabase();
  ShardOptions so;
  so.shard_m = 0.1;  // 625 px tiles; the margin is half the 819 px frame diagonal
  const ShardSplit split = SplitMapDatabase(db, so);
  const ShardManifest& m = split.manifest;
  EXPECT_DOUBLE_EQ(m.tile_px, 625.0);
  EXPECT_NEAR(m.margin_px, 0.5 * std::hypot(640.0, 512.0), 1e-9);
  ASSERT_GE(split.tiles.size(), 6u);
  ASSERT_EQ(split.tiles.size(), m.tiles.size());
  // Where each map feature is stored.
  std::map<Key, std::set<size_t>> stored;
  for (size_t t = 0; t < split.tiles.size(); ++t) {
    const MapDatabase& s = split.tiles[t];
    EXPECT_EQ(m.tiles[t].features, s.features.size());
    EXPECT_EQ(m.tiles[t].images, s.images.size());
    EXPECT_EQ(s.group_cuts, db.group_cuts);
    ASSERT_EQ(s.repeated.size(), s.features.size());
    for (size_t k = 0; k < s.features.size(); ++k) {
      const DatabaseFeature& f = s.features[k];
      ASSERT_LT(f.image, s.images.size());
      EXPECT_TRUE(m.InStoredRegion(m.tiles[t], f.x, f.y)) << "tile " << t << " feature " << k;
      EXPECT_TRUE(stored[KeyOf(s, f)].insert(t).second) << "stored twice in one tile";
    }
  }
  size_t in_two = 0;
  for (size_t k = 0; k < db.features.size(); ++k) {
    const DatabaseFeature& f = db.features[k];
    std::set<size_t> expected;
    for (size_t t = 0; t < m.tiles.size(); ++t)
      if (m.InStoredRegion(m.tiles[t], f.x, f.y)) expected.insert(t);
    ASSERT_FALSE(expected.empty()) << "feature " << k << " in no tile";
    // The tile whose core holds it is among them.
    const int i = static_cast<int>(std::floor(f.x / m.tile_px)), j = static_cast<int>(std::floor(f.y / m.tile_px));
    bool core = false;
    for (size_t t : expected) core |= m.tiles[t].i == i && m.tiles[t].j == j;
    EXPECT_TRUE(core);
    EXPECT_EQ(stored[KeyOf(db, f)], expected) << "feature " << k;
    in_two += expected.size() > 1;
  }
  EXPECT_GT(in_two, 0u);  // the overlap is exercised
  // Merged back, the tiles are the map: every feature once, with its descriptor and flag.
  std::vector<const MapDatabase*> parts;
  for (const MapDatabase& s : split.tiles) parts.push_back(&s);
  const MapDatabase merged = MergeShards(parts);
  ASSERT_EQ(merged.features.size(), db.features.size());
  EXPECT_EQ(merged.images.size(), db.images.size());
  std::map<Key, int> row_of;
  for (size_t k = 0; k < db.features.size(); ++k) row_of[KeyOf(db, db.features[k])] = static_cast<int>(k);
  for (size_t k = 0; k < merged.features.size(); ++k) {
    const int r = row_of.at(KeyOf(merged, merged.features[k]));
    EXPECT_EQ(cv::norm(merged.descriptors.row(static_cast<int>(k)), db.descriptors.row(r), cv::NORM_INF), 0.0);
    EXPECT_EQ(merged.repeated[k], db.repeated[r]);
    EXPECT_EQ(merged.GroupOfScale(merged.features[k].scale), db.GroupOfScale(db.features[r].scale));
  }
}

TEST(ShardSplit, TilesOnTheGlobeAndTilesNearAPrior) {
  const MapDatabase db = GridDatabase();
  ShardOptions so;
  so.shard_m = 0.1;
  const ShardManifest m = SplitMapDatabase(db, so).manifest;
  const MapGeoFrame geo(*db.geo_anchor, db.mm_per_px);
  for (const ShardTile& t : m.tiles) {
    const Eigen::Vector2d back = geo.MapPointOf(t.latitude_deg[2], t.longitude_deg[2]);
    EXPECT_NEAR(back.x(), t.x1, 1e-3);
    EXPECT_NEAR(back.y(), t.y1, 1e-3);
  }
  // A disc inside one core touches that tile only; one across a corner touches four.
  const ShardTile& t0 = m.tiles[0];
  const Eigen::Vector2d inside(0.5 * (t0.x0 + t0.x1), 0.5 * (t0.y0 + t0.y1));
  EXPECT_EQ(m.TilesNear(inside, 10.0), std::vector<int>{0});
  int corner_tiles = 0;
  for (int k : m.TilesNear(Eigen::Vector2d(625.0, 625.0), 10.0)) {
    EXPECT_LE(std::abs(m.tiles[k].i - 0.5), 1.0);
    EXPECT_LE(std::abs(m.tiles[k].j - 0.5), 1.0);
    ++corner_tiles;
  }
  EXPECT_EQ(corner_tiles, 4);
  EXPECT_EQ(m.TilesNear(Eigen::Vector2d(1e6, 1e6), 10.0).size(), 0u);
}

using ShardFiles = ::mgps::testing::TempDirTest;

TEST_F(ShardFiles, ManifestRoundTripAndTilesReadBack) {
  const MapDatabase db = GridDatabase();
  ShardOptions so;
  so.shard_m = 0.1;
  const ShardSplit split = SplitMapDatabase(db, so);
  const std::string manifest = Path("map.mgpsshards");
  WriteShardedMap(manifest, split);
  EXPECT_TRUE(IsShardManifest(manifest));
  EXPECT_TRUE(fs::exists(Path("map.txt")));
  const ShardManifest m = ReadShardManifest(manifest);
  EXPECT_EQ(m.shard_m, split.manifest.shard_m);
  EXPECT_EQ(m.tile_px, split.manifest.tile_px);
  EXPECT_EQ(m.margin_px, split.manifest.margin_px);
  EXPECT_EQ(m.map_features, db.features.size());
  ASSERT_TRUE(m.geo_anchor.has_value());
  EXPECT_EQ(m.geo_anchor->azimuth_deg, 12.5);
  ASSERT_EQ(m.tiles.size(), split.manifest.tiles.size());
  for (size_t t = 0; t < m.tiles.size(); ++t) {
    const ShardTile& a = split.manifest.tiles[t];
    const ShardTile& b = m.tiles[t];
    EXPECT_EQ(std::tie(a.i, a.j, a.x0, a.y0, a.x1, a.y1, a.images, a.features),
              std::tie(b.i, b.j, b.x0, b.y0, b.x1, b.y1, b.images, b.features));
    EXPECT_EQ(a.latitude_deg, b.latitude_deg);
    EXPECT_EQ(b.file, "map.tiles/" + a.file);
    // The tile's file decodes to the features split from the map.
    const MapDatabase back = ReadMapDatabase(Path(b.file));
    ASSERT_EQ(back.features.size(), split.tiles[t].features.size());
    for (size_t k = 0; k < back.features.size(); ++k) {
      EXPECT_EQ(back.features[k].x, split.tiles[t].features[k].x);
      EXPECT_EQ(back.features[k].scale, split.tiles[t].features[k].scale);
    }
    EXPECT_EQ(back.repeated, split.tiles[t].repeated);
  }
  // Byte-identical when written again.
  const std::string first = ReadFileBytes(manifest);
  WriteShardedMap(manifest, split);
  EXPECT_EQ(ReadFileBytes(manifest), first);
  // The header stands for the map (eval --db MANIFEST takes its dims).
  const MapDatabase header = ReadShardedMapHeader(manifest);
  EXPECT_EQ(header.dims, db.dims);
  EXPECT_TRUE(header.features.empty());
  // Split again with larger tiles: the old tiles the new manifest does not name are removed.
  so.shard_m = 0.2;
  const ShardSplit coarse = SplitMapDatabase(db, so);
  ASSERT_LT(coarse.tiles.size(), split.tiles.size());
  WriteShardedMap(manifest, coarse);
  size_t files = 0;
  for (const fs::directory_entry& e : fs::directory_iterator(Path("map.tiles"))) files += e.path().extension() == ".mgpsdb";
  EXPECT_EQ(files, coarse.tiles.size());
  for (const ShardTile& t : ReadShardManifest(manifest).tiles) EXPECT_TRUE(fs::exists(Path(t.file))) << t.file;
}

TEST_F(ShardFiles, TruncatedForeignCorruptAndInconsistentManifestsAreRefused) {
  const MapDatabase db = GridDatabase();
  ShardOptions so;
  so.shard_m = 0.1;
  const std::string manifest = Path("map.mgpsshards");
  WriteShardedMap(manifest, SplitMapDatabase(db, so));
  const std::string bytes = ReadFileBytes(manifest);
  auto write = [&](const std::string& name, const std::string& content) {
    std::ofstream(Path(name), std::ios::binary) << content;
    return Path(name);
  };
  auto read = [](const std::string& p) { return [p]() { ReadShardManifest(p); }; };
  ExpectRejected(read(Path("none.mgpsshards")), Path("none.mgpsshards"), "");
  for (size_t cut : {size_t(10), kBinaryHeaderSize, bytes.size() / 2, bytes.size() - 1}) {
    const std::string p = write("cut" + std::to_string(cut), bytes.substr(0, cut));
    ExpectRejected(read(p), p, "");
  }
  // A .mgpsdb is not a manifest.
  WriteMapDatabase(Path("one.mgpsdb"), db);
  EXPECT_FALSE(IsShardManifest(Path("one.mgpsdb")));
  ExpectRejected(read(Path("one.mgpsdb")), Path("one.mgpsdb"), "");
  std::string flipped = bytes;
  flipped[bytes.size() - 3] ^= 0x40;
  ExpectRejected(read(write("flipped", flipped)), Path("flipped"), "");
  std::string version = bytes;
  version[8] = 9;
  ExpectRejected(read(write("version", version)), Path("version"), "");
  // Contents behind a valid checksum that no writer produces.
  const std::string payload = bytes.substr(kBinaryHeaderSize);
  auto reframed = [&](const std::string& name, const std::string& p) {
    const char magic[8] = {'M', 'G', 'P', 'S', 'S', 'H', 'R', 'D'};
    WriteBinaryFile(Path(name), magic, 1, p);
    return Path(name);
  };
  const size_t tiles_at = 4 * 8 + 2 * 4 + 1 + 4 * 8 + 8;  // shard_m .. margin, mm/px, frame, geo, features
  uint32_t n = 0;
  std::memcpy(&n, payload.data() + tiles_at, 4);
  ASSERT_GT(n, 1u);
  {
    std::string p = payload;
    const double zero = 0;
    std::memcpy(&p[0], &zero, 8);  // shard_m
    ExpectRejected(read(reframed("shard0", p)), Path("shard0"), "shard size");
  }
  {
    std::string p = payload;
    const uint32_t huge = 1u << 30;
    std::memcpy(&p[tiles_at], &huge, 4);
    ExpectRejected(read(reframed("count", p)), Path("count"), "tile count");
  }
  {
    std::string p = payload;
    int32_t i = 0;
    std::memcpy(&i, p.data() + tiles_at + 4, 4);
    ++i;  // the first tile's index no longer matches its bounds
    std::memcpy(&p[tiles_at + 4], &i, 4);
    ExpectRejected(read(reframed("cell", p)), Path("cell"), "grid cell");
  }
  {
    ShardManifest m = ReadShardManifest(manifest);
    m.tiles[1] = m.tiles[0];
    WriteShardManifest(Path("twice"), m);
    ExpectRejected(read(Path("twice")), Path("twice"), "listed twice");
    m = ReadShardManifest(manifest);
    m.tiles[0].file = "../elsewhere.mgpsdb";
    WriteShardManifest(Path("escape"), m);
    ExpectRejected(read(Path("escape")), Path("escape"), "within the manifest's folder");
  }
  ExpectRejected(read(reframed("trailing", payload + "x")), Path("trailing"), "trailing");
  // A manifest whose tile file is missing fails when the map is opened.
  fs::remove(Path(ReadShardManifest(manifest).tiles[0].file));
  ExpectRejected([&]() { ShardedMap map(manifest, LocateOptions()); }, Path("map.tiles/"), "");
}

TEST(ShardOptions, BadValuesAreRefused) {
  ShardOptions o;
  EXPECT_TRUE(o.Check());
  o.shard_m = -1;
  EXPECT_FALSE(o.Check());
  o.shard_m = 1;
  o.overlap_frames = -0.5;
  EXPECT_FALSE(o.Check());
  LocateStageOptions l;
  l.db = "x";
  l.image = "y";
  l.prior = "1,2";
  l.prior_map = "3,4";
  EXPECT_FALSE(l.Check());
  l.prior_map.clear();
  l.prior_radius_m = 0;
  EXPECT_FALSE(l.Check());
}

// A small map (16 x 16 cm) built whole and in tiles of 6 cm (a frame is 51 x 41 mm), from the truth.
class ShardedLocate : public ::mgps::testing::SmallMapSuite<ShardedLocate> {
 public:
  static SynthOptions MapOptions() { return ::mgps::testing::SmallMapOptions("asphalt", 0.16, 3, 16); }
  static constexpr bool kCheckRepeats = false;
  static constexpr const char* kName = "database_shards";

 protected:
  static void SetUpTestSuite() {
    SmallMapSuite<ShardedLocate>::SetUpTestSuite();
    summary_ = new BuildDbStageSummary(RunBuildDbStage(ShardedBuild(2, "shards/map.mgpsshards")));
  }
  // The small map from its truth in tiles of 6 cm, without the repeat check, into D(out).
  static BuildDbStageOptions ShardedBuild(int threads, const std::string& out) {
    BuildDbStageOptions b;
    b.capture = D("db");
    b.work = D("work");
    b.poses = "truth";
    b.db.threads = threads;
    b.check_repeats = false;
    b.shards.shard_m = 0.06;
    b.out = D(out);
    return b;
  }
  static void TearDownTestSuite() {
    delete summary_;
    SmallMapSuite<ShardedLocate>::TearDownTestSuite();
  }
  // The test frames' centres from their truth, map px.
  static std::vector<Eigen::Vector2d> TruthCentres() {
    const Capture test = ReadCapture(D("test"));
    std::vector<Eigen::Vector2d> out;
    const Eigen::Vector2d c((test.info.camera.width - 1) * 0.5, (test.info.camera.height - 1) * 0.5);
    for (const FrameRecord& f : test.frames) out.push_back(f.TruthSimilarity() * c);
    return out;
  }
  static LocateStageSummary Locate(const std::string& db, const std::string& out, const std::string& priors = "",
                                   double radius_m = 0.005) {
    LocateStageOptions o;
    o.db = db;
    o.capture = D("test");
    o.out = out;
    o.threads = 2;
    o.priors = priors;
    o.prior_radius_m = radius_m;
    return RunLocateStage(o);
  }
  static inline BuildDbStageSummary* summary_ = nullptr;
};

TEST_F(ShardedLocate, APriorSearchesOnlyTheNearTilesAndFindsQueriesAtTileBorders) {
  const ShardManifest m = ReadShardManifest(D("shards/map.mgpsshards"));
  ASSERT_EQ(summary_->tiles, m.tiles.size());
  ASSERT_GE(m.tiles.size(), 9u);  // 3 x 3 over the map, more where jitter pushes features past 0
  const Capture test = ReadCapture(D("test"));
  const std::vector<Eigen::Vector2d> centres = TruthCentres();
  {
    std::ofstream priors(D("priors.csv"));
    priors << "image,x_px,y_px\n";
    for (size_t i = 0; i < centres.size(); ++i)
      priors << test.frames[i].file << "," << centres[i].x() << "," << centres[i].y() << "\n";
  }
  const LocateStageSummary whole = Locate(D("work/map.mgpsdb"), D("whole.csv"));
  const LocateStageSummary near = Locate(D("shards/map.mgpsshards"), D("near.csv"), D("priors.csv"));
  EXPECT_TRUE(near.sharded);
  EXPECT_EQ(near.shards.queries_with_prior, centres.size());
  EXPECT_EQ(near.shards.queries_all_tiles, 0u);
  // A 5 mm disc touches at most the 4 tiles around a corner, most often one.
  EXPECT_LE(near.shards.mean_tiles_searched, 2.5);
  EXPECT_GE(near.shards.mean_tiles_searched, 1.0);
  EXPECT_LT(near.shards.tile_loads, 2 * near.shards.searches_built);
  // The chance model's area is the part searched, less than the whole map's.
  EXPECT_GT(near.shards.mean_area_searched_m2, 0.0);
  EXPECT_LT(near.shards.mean_area_searched_m2, 0.9 * 0.16 * 0.16);
  EXPECT_EQ(near.wrong_localized, 0u);
  EXPECT_GE(near.correct + 1, whole.correct);
  // Queries whose centre is within a quarter frame of a tile border localize.
  const std::vector<ResultRow> rows = ReadResultsCsv(D("near.csv"));
  ASSERT_EQ(rows.size(), centres.size());
  int border = 0, border_correct = 0;
  for (size_t i = 0; i < rows.size(); ++i) {
    const double fx = centres[i].x() / m.tile_px, fy = centres[i].y() / m.tile_px;
    const double to_border = std::min(std::abs(fx - std::round(fx)), std::abs(fy - std::round(fy))) * m.tile_px;
    if (to_border > 0.25 * 320) continue;
    ++border;
    border_correct += rows[i].correct;
  }
  ASSERT_GT(border, 0);
  EXPECT_GE(border_correct, border - 1) << border_correct << " of " << border << " border queries correct";
  EXPECT_GT(border_correct, 0);
}

TEST_F(ShardedLocate, ASequenceIsTrackedOverTheTilesNearItsLastPose) {
  const size_t tiles = ReadShardManifest(D("shards/map.mgpsshards")).tiles.size();
  LocateStageOptions o;
  o.capture = D("test");
  o.track = true;
  o.prior_radius_m = 0.03;
  o.db = D("work/map.mgpsdb");
  o.out = D("track-whole.csv");
  const LocateStageSummary whole = RunLocateStage(o);
  o.db = D("shards/map.mgpsshards");
  o.out = D("track-tiles.csv");
  const LocateStageSummary sharded = RunLocateStage(o);
  EXPECT_TRUE(sharded.sharded);
  EXPECT_EQ(sharded.wrong_localized, 0u);
  EXPECT_GE(sharded.localized + 1, whole.localized);
  // The first frame searches every tile; once the track has a pose, only those near it.
  EXPECT_GE(sharded.shards.queries_with_prior + 1, sharded.queries);
  EXPECT_LT(sharded.shards.mean_tiles_searched, 0.75 * static_cast<double>(tiles));
  const std::vector<ResultRow> rows = ReadResultsCsv(D("track-tiles.csv"));
  ASSERT_EQ(rows.size(), sharded.queries);
  for (const ResultRow& r : rows) EXPECT_TRUE(r.mode == "tracked" || r.mode == "global" || r.mode == "lost") << r.mode;
  std::cout << "track over " << tiles << " tiles: " << sharded.localized << " of " << sharded.queries << " ("
            << sharded.tracked << " tracked), " << sharded.shards.mean_tiles_searched << " tiles per frame; one database: "
            << whole.localized << " (" << whole.tracked << " tracked)\n";
}

TEST_F(ShardedLocate, WithoutAPriorEveryTileIsSearched) {
  const size_t tiles = ReadShardManifest(D("shards/map.mgpsshards")).tiles.size();
  const LocateStageSummary all = Locate(D("shards/map.mgpsshards"), D("all.csv"));
  EXPECT_EQ(all.shards.tiles, tiles);
  EXPECT_EQ(all.shards.queries_with_prior, 0u);
  EXPECT_EQ(all.shards.queries_all_tiles, all.queries);
  EXPECT_DOUBLE_EQ(all.shards.mean_tiles_searched, static_cast<double>(tiles));
  EXPECT_EQ(all.shards.searches_built, 1u);
  EXPECT_EQ(all.shards.tile_loads, tiles);
  const LocateStageSummary whole = Locate(D("work/map.mgpsdb"), D("whole.csv"));
  EXPECT_NEAR(all.shards.mean_area_searched_m2, ReadMapDatabase(D("work/map.mgpsdb")).CoveredAreaM2(), 1e-3);
  EXPECT_EQ(all.wrong_localized, 0u);
  EXPECT_GE(all.correct + 1, whole.correct);
  // Byte-identical results whatever the thread count.
  LocateStageOptions o;
  o.db = D("shards/map.mgpsshards");
  o.capture = D("test");
  o.out = D("all1.csv");
  o.threads = 1;
  RunLocateStage(o);
  const auto strip_times = [](const std::string& path) {
    std::vector<ResultRow> rows = ReadResultsCsv(path);
    std::string s;
    for (const ResultRow& r : rows)
      s += r.image + std::to_string(r.locate.localized) + std::to_string(r.locate.map_from_frame.t.x()) +
           std::to_string(r.locate.inliers) + r.locate.reason + "\n";
    return s;
  };
  EXPECT_EQ(strip_times(D("all.csv")), strip_times(D("all1.csv")));
}

TEST_F(ShardedLocate, TheTilesAreTheSameBytesWhateverTheThreadCount) {
  RunBuildDbStage(ShardedBuild(1, "shards1/map.mgpsshards"));
  EXPECT_EQ(ReadFileBytes(D("shards1/map.mgpsshards")), ReadFileBytes(D("shards/map.mgpsshards")));
  for (const ShardTile& t : ReadShardManifest(D("shards/map.mgpsshards")).tiles)
    EXPECT_EQ(ReadFileBytes(D("shards1/" + t.file)), ReadFileBytes(D("shards/" + t.file))) << t.file;
}

TEST_F(ShardedLocate, ALatitudeLongitudePriorOnAGeoreferencedMap) {
  // The whole map placed on the globe, cut into the same tiles.
  MapDatabase db = ReadMapDatabase(D("work/map.mgpsdb"));
  db.geo_anchor = GeoAnchor{47.3769, 8.5417, 408.0, 30.0};
  ShardOptions so;
  so.shard_m = 0.06;
  WriteShardedMap(D("geo/map.mgpsshards"), SplitMapDatabase(db, so));
  const ShardManifest m = ReadShardManifest(D("geo/map.mgpsshards"));
  ASSERT_TRUE(m.geo_anchor.has_value());
  // One prior for every query: the centre of the first test frame, 1 mm around it.
  const Eigen::Vector2d centre = TruthCentres()[0];
  double lat = 0, lon = 0;
  MapGeoFrame(*m.geo_anchor, m.mm_per_px).LatLonOf(centre, &lat, &lon);
  LocateStageOptions o;
  o.db = D("geo/map.mgpsshards");
  o.capture = D("test");
  o.out = D("geo.csv");
  o.threads = 2;
  o.prior = FormatFixed(lat, 10) + "," + FormatFixed(lon, 10);
  o.prior_radius_m = 0.001;
  const LocateStageSummary s = RunLocateStage(o);
  const std::vector<int> expected = m.TilesNear(centre, 0.001 * 1000 / m.mm_per_px);
  ASSERT_FALSE(expected.empty());
  EXPECT_EQ(s.shards.queries_with_prior, s.queries);
  EXPECT_DOUBLE_EQ(s.shards.mean_tiles_searched, static_cast<double>(expected.size()));
  EXPECT_EQ(s.shards.searches_built, 1u);
  // The first frame is found there, on the globe; frames elsewhere are not found in its tiles
  // (and never with a wrong pose).
  const std::vector<ResultRow> rows = ReadResultsCsv(D("geo.csv"));
  ASSERT_FALSE(rows.empty());
  EXPECT_TRUE(rows[0].correct) << rows[0].locate.reason;
  EXPECT_EQ(s.wrong_localized, 0u);
  EXPECT_LT(s.localized, s.queries);
  const std::string text = ReadFileBytes(D("geo.csv"));
  EXPECT_NE(text.find(",47.37"), std::string::npos);
}

TEST_F(ShardedLocate, APriorOnAOneDatabaseMapOrFarFromEveryTileIsExplained) {
  LocateStageOptions o;
  o.db = D("work/map.mgpsdb");
  o.capture = D("test");
  o.out = D("x.csv");
  o.prior_map = "100,100";
  EXPECT_THROW(RunLocateStage(o), UsageError);
  o.db = D("shards/map.mgpsshards");
  o.prior_map = "1e6,1e6";
  const LocateStageSummary far = RunLocateStage(o);
  EXPECT_EQ(far.localized, 0u);
  const std::vector<ResultRow> rows = ReadResultsCsv(D("x.csv"));
  ASSERT_FALSE(rows.empty());
  EXPECT_NE(rows[0].locate.reason.find("no map tile within"), std::string::npos) << rows[0].locate.reason;
  // Latitude / longitude needs a georeferenced map (the synthetic one has no anchor).
  o.prior_map.clear();
  o.prior = "40.0,-74.0";
  EXPECT_THROW(RunLocateStage(o), UsageError);
}

}  // namespace
}  // namespace mgps
