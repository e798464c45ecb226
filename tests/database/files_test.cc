// .mgpsdb and .pca files: round trips, and truncated, foreign, corrupt or version-mismatched
// files rejected with a message naming the file.
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <random>

#include <cstring>

#include <cmath>

#include <gtest/gtest.h>

#include "core/binary_io.h"
#include "core/error.h"
#include "core/features.h"
#include "database/localizer.h"
#include "database/map_database.h"
#include "database/pca.h"
#include "datasets/pose_table.h"
#include "database/sampling.h"
#include "tests/database/random_features.h"
#include "tests/test_util.h"

namespace mgps {
namespace {
namespace fs = std::filesystem;
using ::mgps::testing::ExpectRejected;

class DatabaseFiles : public ::mgps::testing::TempDirTest {
 protected:
  std::string D(const std::string& name) const { return Path(name); }
};

cv::Mat RandomDescriptors(int n, uint64_t seed) { return ::mgps::testing::RandomUnitDescriptors(n, seed, 7, 3.0f); }

// A small database from three fake images of 80 features each.
MapDatabase SmallDatabase(const std::string& encoding) {
  const PcaBasis basis = TrainPca(RandomDescriptors(500, 1), 32);
  std::vector<DatabaseSource> sources;
  for (int i = 0; i < 3; ++i) sources.push_back({"frames/f" + std::to_string(i) + ".png", Sim2(1.002, 0.3 * i, Eigen::Vector2d(100.0 * i, -50.0 * i))});
  BuildDbOptions o;
  o.encoding = encoding;
  o.features_per_image = 50;
  o.threads = 2;
  MapDatabase db = ::mgps::testing::FakeMapDatabase(sources, 80, 7, basis, o);
  db.name = "small";
  db.texture = "asphalt";
  db.geo_anchor = GeoAnchor{40.35, -74.65, 30.0, 12.5};
  return db;
}

void ExpectSame(const MapDatabase& a, const MapDatabase& b) {
  EXPECT_EQ(a.dims, b.dims);
  EXPECT_EQ(a.encoding, b.encoding);
  EXPECT_EQ(a.name, b.name);
  EXPECT_EQ(a.texture, b.texture);
  EXPECT_EQ(a.frame_width, b.frame_width);
  EXPECT_EQ(a.group_cuts, b.group_cuts);
  EXPECT_EQ(a.group_begin, b.group_begin);
  ASSERT_TRUE(b.geo_anchor.has_value());
  EXPECT_EQ(a.geo_anchor->azimuth_deg, b.geo_anchor->azimuth_deg);
  ASSERT_EQ(a.images.size(), b.images.size());
  for (size_t i = 0; i < a.images.size(); ++i) {
    EXPECT_EQ(a.images[i].path, b.images[i].path);
    EXPECT_EQ(a.images[i].map_from_frame.t, b.images[i].map_from_frame.t);
    EXPECT_EQ(a.images[i].map_from_frame.scale, b.images[i].map_from_frame.scale);
  }
  ASSERT_EQ(a.features.size(), b.features.size());
  for (size_t i = 0; i < a.features.size(); ++i) {
    EXPECT_EQ(a.features[i].x, b.features[i].x);
    EXPECT_EQ(a.features[i].angle, b.features[i].angle);
    EXPECT_EQ(a.features[i].image, b.features[i].image);
  }
  EXPECT_EQ(cv::norm(a.descriptors, b.descriptors, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(a.basis.components, b.basis.components, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(a.basis.mean, b.basis.mean, cv::NORM_INF), 0.0);
  ASSERT_EQ(a.sift.has_value(), b.sift.has_value());
  if (a.sift) {
    EXPECT_TRUE(SameSiftSettings(*a.sift, *b.sift)) << DescribeSift(*a.sift) << " vs " << DescribeSift(*b.sift);
  }
}

// Offset of the end of the three strings of a .mgpsdb payload (before the SIFT settings).
size_t StringsEnd(const std::string& payload) {
  size_t at = 81;  // counts, seed, frame size, mm per px, geo anchor
  for (int i = 0; i < 3; ++i) {
    uint32_t len = 0;
    std::memcpy(&len, payload.data() + at, 4);
    at += 4 + len;
  }
  return at;
}

// Offset of the compact pose block (quantization, counts, codes) of the payload of `db` (of the
// given file version: 6 has the first octave and octaves after the keypoint grid).
size_t PoseBlock(const std::string& payload, const MapDatabase& db, int version = 6) {
  size_t at = StringsEnd(payload) + 65 + 4 + (version >= 6 ? 8 : 0);  // SIFT settings
  uint32_t d = 0;
  std::memcpy(&d, payload.data() + at, 4);
  at += 4 + size_t(d) * 4 * (1 + db.dims);                   // basis
  at += (db.group_cuts.size() + db.group_begin.size()) * 4;  // groups
  for (size_t i = 0; i < db.images.size(); ++i) {
    uint32_t len = 0;
    std::memcpy(&len, payload.data() + at, 4);
    at += 4 + len + 32;
  }
  return at;
}

// The version 5 payload of `db` (a version 6 one less its 8 octave bytes) rewritten as version 4: the compact pose block replaced by the
// float map poses and image index of every feature.
std::string AsVersion4(const std::string& payload, const MapDatabase& db) {
  const size_t at = PoseBlock(payload, db, 5);
  const size_t compact = 40 + 2 * size_t(db.num_groups()) * db.images.size() + 7 * db.features.size();
  std::string floats;
  for (const DatabaseFeature& f : db.features) {
    for (float v : {f.x, f.y, f.angle, f.scale}) floats.append(reinterpret_cast<const char*>(&v), 4);
    floats.append(reinterpret_cast<const char*>(&f.image), 4);
  }
  return payload.substr(0, at) + floats + payload.substr(at + compact);
}

TEST_F(DatabaseFiles, CompactPosesRoundTripAndTheirCountsAreChecked) {
  const MapDatabase db = SmallDatabase("uint8");
  WriteMapDatabase(D("c.mgpsdb"), db);
  const MapDatabase back = ReadMapDatabase(D("c.mgpsdb"));
  ExpectSame(db, back);
  // The quantization is as fine as the codes allow over the keypoints' range (the fake
  // keypoints span 640 x 512 px and 3-43 px): a hundredth of a pixel, 1 % of scale.
  EXPECT_LE(back.pose_codes.step_px, 640.0 / 65535);
  EXPECT_LE(back.pose_codes.log_scale_step, std::log(43.0 / 3.0) / 255);
  EXPECT_EQ(back.pose_codes.x, db.pose_codes.x);
  EXPECT_EQ(back.pose_codes.angle, db.pose_codes.angle);
  EXPECT_EQ(back.pose_codes.scale, db.pose_codes.scale);
  const std::string payload = ReadBinaryFile(D("c.mgpsdb"), "MGPSMPDB", 6, 6);
  const size_t counts = PoseBlock(payload, db) + 40;
  uint16_t first = 0;
  std::memcpy(&first, payload.data() + counts, 2);
  EXPECT_GT(first, 0);  // image 0 has features in the smallest-scale group
  for (const int delta : {1, -1}) {
    std::string bad = payload;
    const uint16_t v = static_cast<uint16_t>(first + delta);
    std::memcpy(&bad[counts], &v, 2);
    WriteBinaryFile(D("counts.mgpsdb"), "MGPSMPDB", 6, bad);
    ExpectRejected([&] { ReadMapDatabase(D("counts.mgpsdb")); }, D("counts.mgpsdb"), "feature counts of scale group 0");
  }
}

TEST_F(DatabaseFiles, SiftSettingsTravelWithTheDatabase) {
  MapDatabase db = SmallDatabase("float32");
  ASSERT_TRUE(db.sift.has_value());
  db.sift->contrast_threshold = 0.03;
  db.sift->min_features_per_mpx = 700;
  db.sift->max_features = 400;
  db.sift->keypoint_grid = 4;
  db.sift->first_octave = 0;
  db.sift->octaves = 5;
  WriteMapDatabase(D("s.mgpsdb"), db);
  const MapDatabase back = ReadMapDatabase(D("s.mgpsdb"));
  ASSERT_TRUE(back.sift.has_value());
  EXPECT_EQ(back.sift->contrast_threshold, 0.03);
  EXPECT_EQ(back.sift->min_features_per_mpx, 700);
  EXPECT_EQ(back.sift->keypoint_grid, 4);
  EXPECT_EQ(back.sift->first_octave, 0);
  EXPECT_EQ(back.sift->octaves, 5);
  EXPECT_TRUE(SameSiftSettings(*back.sift, *db.sift));
  ExpectSame(db, back);
  uint32_t version = 0;
  std::string payload = ReadBinaryFile(D("s.mgpsdb"), "MGPSMPDB", 1, 6, &version);
  EXPECT_EQ(version, 6u);
  const size_t at = StringsEnd(payload);
  // Settings out of range behind a valid checksum are refused: a first octave other than -1
  // or 0, a negative octave count, octaves with OpenCV's SIFT.
  for (const std::pair<int32_t, int32_t>& bad : {std::pair<int32_t, int32_t>{1, 0}, {0, -1}, {-1, 3}}) {
    std::string p = payload;
    std::memcpy(&p[at + 69], &bad.first, 4);
    std::memcpy(&p[at + 73], &bad.second, 4);
    WriteBinaryFile(D("bad_octave.mgpsdb"), "MGPSMPDB", 6, p);
    EXPECT_THROW(ReadMapDatabase(D("bad_octave.mgpsdb")), FileError) << bad.first << " " << bad.second;
  }
  // A version 5 file (no first octave and octaves after the grid) reads with OpenCV's SIFT.
  payload.erase(at + 69, 8);
  db.sift->first_octave = -1;
  db.sift->octaves = 0;
  WriteBinaryFile(D("v5.mgpsdb"), "MGPSMPDB", 5, payload);
  const MapDatabase v5 = ReadMapDatabase(D("v5.mgpsdb"));
  ASSERT_TRUE(v5.sift.has_value());
  EXPECT_TRUE(SameSiftSettings(*v5.sift, *db.sift));
  ExpectSame(db, v5);
  // A version 4 file (float feature poses) reads to the same database.
  payload = AsVersion4(payload, db);
  WriteBinaryFile(D("v4.mgpsdb"), "MGPSMPDB", 4, payload);
  const MapDatabase v4 = ReadMapDatabase(D("v4.mgpsdb"));
  ExpectSame(db, v4);
  // A version 3 file (no keypoint grid after the 65-byte settings block) reads with the grid 0.
  payload.erase(at + 65, 4);
  WriteBinaryFile(D("v3.mgpsdb"), "MGPSMPDB", 3, payload);
  const MapDatabase v3 = ReadMapDatabase(D("v3.mgpsdb"));
  ASSERT_TRUE(v3.sift.has_value());
  EXPECT_EQ(v3.sift->keypoint_grid, 0);
  EXPECT_EQ(v3.sift->max_features, 400);
  EXPECT_EQ(v3.features.size(), db.features.size());
  // A version 1 file (no settings block) still reads, with the settings unknown: the same
  // payload without the repeat-check byte (version 3, before the descriptors) and without the
  // 65-byte block that follows the three strings.
  const size_t repeat_byte = payload.size() - db.descriptors.total() * sizeof(float) - 1;
  ASSERT_EQ(payload[repeat_byte], 0);
  payload.erase(repeat_byte, 1);
  payload.erase(at, 65);
  WriteBinaryFile(D("v1.mgpsdb"), "MGPSMPDB", 1, payload);
  const MapDatabase old = ReadMapDatabase(D("v1.mgpsdb"));
  EXPECT_FALSE(old.sift.has_value());
  EXPECT_EQ(old.features.size(), db.features.size());
  EXPECT_EQ(cv::norm(old.descriptors, db.descriptors, cv::NORM_INF), 0.0);
  // A settings block that fails its checks is refused.
  std::string bad = ReadBinaryFile(D("s.mgpsdb"), "MGPSMPDB", 1, 6);
  const double nan = std::nan("");
  std::memcpy(&bad[at + 1], &nan, sizeof(double));  // downscale
  WriteBinaryFile(D("bad.mgpsdb"), "MGPSMPDB", 6, bad);
  EXPECT_THROW(ReadMapDatabase(D("bad.mgpsdb")), FileError);
  std::string bad_grid = ReadBinaryFile(D("s.mgpsdb"), "MGPSMPDB", 1, 6);
  const int32_t grid = -1;
  std::memcpy(&bad_grid[at + 65], &grid, sizeof(grid));
  WriteBinaryFile(D("bad_grid.mgpsdb"), "MGPSMPDB", 6, bad_grid);
  EXPECT_THROW(ReadMapDatabase(D("bad_grid.mgpsdb")), FileError);
}

TEST_F(DatabaseFiles, RepeatFlagsRoundTripAndAreChecked) {
  MapDatabase db = SmallDatabase("uint8");
  const size_t n = db.features.size();
  ASSERT_GT(n % 8, 0u);  // a partly used last byte
  db.repeated.assign(n, 0);
  for (size_t i = 0; i < n; i += 7) db.repeated[i] = 1;
  db.repeated[n - 1] = 1;
  WriteMapDatabase(D("r.mgpsdb"), db);
  const MapDatabase back = ReadMapDatabase(D("r.mgpsdb"));
  EXPECT_EQ(back.repeated, db.repeated);
  // Unchecked stays unchecked (no flags at all, not all-clear).
  db.repeated.clear();
  WriteMapDatabase(D("u.mgpsdb"), db);
  EXPECT_TRUE(ReadMapDatabase(D("u.mgpsdb")).repeated.empty());
  // A flag beyond the last feature, a bad checked byte, or a cut bit block is refused.
  const std::string payload = ReadBinaryFile(D("r.mgpsdb"), "MGPSMPDB", 6, 6);
  const size_t bits = (n + 7) / 8;
  const size_t tail = 2 * db.dims * sizeof(float) + n * db.dims;  // uint8 codes and their scales
  const size_t last = payload.size() - tail - 1, flag = last - bits;
  ASSERT_EQ(payload[flag], 1);
  std::string beyond = payload;
  beyond[last] = static_cast<char>(0xff);
  WriteBinaryFile(D("beyond.mgpsdb"), "MGPSMPDB", 6, beyond);
  EXPECT_THROW(ReadMapDatabase(D("beyond.mgpsdb")), FileError);
  std::string two = payload;
  two[flag] = 2;
  WriteBinaryFile(D("two.mgpsdb"), "MGPSMPDB", 6, two);
  EXPECT_THROW(ReadMapDatabase(D("two.mgpsdb")), FileError);
  std::string cut = payload;
  cut.erase(flag + 1, 1);
  WriteBinaryFile(D("cut.mgpsdb"), "MGPSMPDB", 6, cut);
  EXPECT_THROW(ReadMapDatabase(D("cut.mgpsdb")), FileError);
}

TEST(BuildDbOptions, TheByteBudgetSetsTheFeatureCount) {
  BuildDbOptions o;
  EXPECT_EQ(o.features_per_image, 0);
  o.dims = 8;
  o.encoding = "uint8";
  // Less 2 bytes per scale group for the image's counts; 7 bytes of pose a feature.
  EXPECT_EQ(o.FeaturesPerImage(), (4096 - 20) / 15);
  o.dims = 16;
  EXPECT_EQ(o.FeaturesPerImage(), (4096 - 20) / 23);
  o.encoding = "float32";
  EXPECT_EQ(o.FeaturesPerImage(), (4096 - 20) / 71);  // about the paper's 50
  o.features_per_image = 50;
  EXPECT_EQ(o.FeaturesPerImage(), 50);
  o.features_per_image = 0;
  o.bytes_per_image = 10;
  EXPECT_FALSE(o.Check());
}

TEST_F(DatabaseFiles, BuildSamplesGroupsAndIsDeterministic) {
  const MapDatabase a = SmallDatabase("float32");
  EXPECT_EQ(a.features.size(), 150u);  // 50 of 80 per image
  EXPECT_EQ(a.num_groups(), 10);
  for (int g = 0; g < a.num_groups(); ++g) {
    // Quantile cuts: 15 each, give or take the features that share a (quantized) scale.
    EXPECT_NEAR(static_cast<double>(a.group_begin[g + 1] - a.group_begin[g]), 15.0, 2.0);
    for (uint32_t i = a.group_begin[g]; i < a.group_begin[g + 1]; ++i) EXPECT_EQ(a.GroupOfScale(a.features[i].scale), g);
  }
  const MapDatabase b = SmallDatabase("float32");
  EXPECT_EQ(cv::norm(a.descriptors, b.descriptors, cv::NORM_INF), 0.0);
  EXPECT_EQ(SampleIndices(100, 10, 3), SampleIndices(100, 10, 3));
  EXPECT_NE(SampleIndices(100, 10, 3), SampleIndices(100, 10, 4));
}

TEST_F(DatabaseFiles, RoundTripFloatAndUint8) {
  for (const std::string enc : {"float32", "uint8"}) {
    const MapDatabase db = SmallDatabase(enc);
    WriteMapDatabase(D("map.mgpsdb"), db);
    ExpectSame(db, ReadMapDatabase(D("map.mgpsdb")));
  }
  // uint8 is compact and close to float.
  const MapDatabase f = SmallDatabase("float32"), q = SmallDatabase("uint8");
  WriteMapDatabase(D("f.mgpsdb"), f);
  WriteMapDatabase(D("q.mgpsdb"), q);
  EXPECT_LT(fs::file_size(D("q.mgpsdb")), fs::file_size(D("f.mgpsdb")));
  double lo, hi;
  cv::minMaxLoc(f.descriptors, &lo, &hi);
  EXPECT_LT(cv::norm(f.descriptors, q.descriptors, cv::NORM_INF), (hi - lo) / 255.0);
}

TEST_F(DatabaseFiles, PcaRoundTripAndProjection) {
  const cv::Mat x = RandomDescriptors(400, 2);
  const PcaBasis b = TrainPca(x, 16);
  EXPECT_EQ(b.max_dims(), 16);
  EXPECT_GE(b.eigenvalues[0], b.eigenvalues[15]);
  // Components are orthonormal and the projection subtracts the mean.
  cv::Mat gram = b.components * b.components.t();
  EXPECT_LT(cv::norm(gram, cv::Mat::eye(16, 16, CV_32F), cv::NORM_INF), 1e-4);
  const cv::Mat p = b.Project(b.mean, 16);
  EXPECT_LT(cv::norm(p, cv::NORM_INF), 1e-6);
  WritePcaBasis(D("b.pca"), b);
  const PcaBasis r = ReadPcaBasis(D("b.pca"));
  EXPECT_EQ(cv::norm(r.components, b.components, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(r.Project(x, 8), b.Project(x, 8), cv::NORM_INF), 0.0);
}

TEST_F(DatabaseFiles, ShippedUniversalBasisLoads) {
  const PcaBasis b = ReadPcaBasis(UniversalBasisPath());
  EXPECT_EQ(b.input_dim(), 128);
  EXPECT_GE(b.max_dims(), 16);
}


TEST_F(DatabaseFiles, BadFilesAreRejected) {
  WriteMapDatabase(D("map.mgpsdb"), SmallDatabase("float32"));
  WritePcaBasis(D("b.pca"), TrainPca(RandomDescriptors(300, 3), 16));
  for (const std::string name : {"map.mgpsdb", "b.pca"}) {
    const std::string good = D(name), path = D("bad_" + name);
    auto read = [&] {
      if (name == "b.pca") {
        ReadPcaBasis(path);
      } else {
        ReadMapDatabase(path);
      }
    };
    const std::string bytes = ReadFileBytes(good);
    // Truncated.
    WriteFileAtomic(path, bytes.substr(0, bytes.size() - 10));
    ExpectRejected(read, path, "truncated");
    WriteFileAtomic(path, bytes.substr(0, 12));
    ExpectRejected(read, path, "truncated");
    // Foreign: a .feat file, and text.
    FeatureSet f;
    f.descriptors = cv::Mat(0, 128, CV_32F);
    WriteFeatures(path, f);
    ExpectRejected(read, path, "magic");
    WriteFileAtomic(path, "index,x,y,theta\n0,1,2,3\n and more text to fill a header");
    ExpectRejected(read, path, "magic");
    // A newer format version.
    std::string v = bytes;
    v[8] = 99;
    WriteFileAtomic(path, v);
    ExpectRejected(read, path, "version");
    // A flipped payload byte.
    std::string c = bytes;
    c[kBinaryHeaderSize + 3] ^= 0x40;
    WriteFileAtomic(path, c);
    ExpectRejected(read, path, "checksum");
    // Missing.
    ExpectRejected([&] { name == "b.pca" ? (void)ReadPcaBasis(D("none")) : (void)ReadMapDatabase(D("none")); },
                   D("none"), "no such file");
  }
}

TEST_F(DatabaseFiles, PosesCsv) {
  WriteFileAtomic(D("poses.csv"), "index,x,y,theta,component\n0,1.5,2.5,0.1,0\n3,-4,5,-3,1\n");
  const auto p = ReadPoseTable(D("poses.csv"));
  ASSERT_EQ(p.size(), 2u);
  EXPECT_EQ(p[1].index, 3);
  EXPECT_DOUBLE_EQ(p[1].map_from_frame.t.x(), -4.0);
  EXPECT_EQ(p[1].component, 1);
  WriteFileAtomic(D("bad.csv"), "index,x,y\n0,1,2\n");
  ExpectRejected([&] { ReadPoseTable(D("bad.csv")); }, D("bad.csv"), "theta");
  WriteFileAtomic(D("bad2.csv"), "index,x,y,theta\n0,1,zz,2\n");
  ExpectRejected([&] { ReadPoseTable(D("bad2.csv")); }, D("bad2.csv") + ":2", "bad number 'zz'");
}

// Hostile but well-formed databases: the checksum is right (the writer framed them), the values
// are not. Each is written through the library with one bad value injected and must be refused.
TEST_F(DatabaseFiles, HostileValuesBehindAValidChecksumAreRefused) {
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const float inf = std::numeric_limits<float>::infinity();
  struct Case {
    const char* name;
    const char* encoding;
    std::function<void(MapDatabase*)> spoil;
    const char* message;
  };
  const std::vector<Case> cases = {
      {"basis mean NaN", "float32", [&](MapDatabase* db) { db->basis.mean.at<float>(0, 3) = nan; }, "basis mean"},
      {"basis component inf", "float32", [&](MapDatabase* db) { db->basis.components.at<float>(1, 2) = inf; },
       "basis component"},
      {"basis component huge", "float32", [&](MapDatabase* db) { db->basis.components.at<float>(0, 0) = 1e30f; },
       "basis component"},
      {"descriptor NaN", "float32", [&](MapDatabase* db) { db->descriptors.at<float>(5, 1) = nan; }, "descriptor"},
      {"descriptor huge", "float32", [&](MapDatabase* db) { db->descriptors.at<float>(0, 0) = -1e20f; }, "descriptor"},
      {"quantization offset NaN", "uint8", [&](MapDatabase* db) { db->quant_offset[2] = nan; }, "quantization offset"},
      {"quantization step inf", "uint8", [&](MapDatabase* db) { db->quant_step[0] = inf; }, "quantization step"},
      {"quantization step 0", "uint8", [&](MapDatabase* db) { db->quant_step[1] = 0; }, "quantization step"},
      {"pose step NaN", "float32", [&](MapDatabase* db) { db->pose_codes.step_px = nan; }, "pose quantization"},
      {"pose step 0", "uint8", [&](MapDatabase* db) { db->pose_codes.step_px = 0; }, "pose quantization"},
      {"pose origin 1e8", "float32", [&](MapDatabase* db) { db->pose_codes.origin_y = 1e8; }, "pose quantization"},
      {"pose origin inf", "float32", [&](MapDatabase* db) { db->pose_codes.origin_x = inf; }, "pose quantization"},
      {"log scale step inf", "float32", [&](MapDatabase* db) { db->pose_codes.log_scale_step = inf; },
       "pose quantization"},
      {"log scale origin -30", "float32",
       [&](MapDatabase* db) { db->pose_codes.log_scale_origin = -30; }, "pose quantization"},
      {"image x inf", "float32", [&](MapDatabase* db) { db->images[1].map_from_frame.t.x() = inf; }, "image 1"},
      {"image y 1e8", "float32", [&](MapDatabase* db) { db->images[2].map_from_frame.t.y() = -1e8; }, "image 2"},
      {"image theta NaN", "float32", [&](MapDatabase* db) { db->images[0].map_from_frame.theta = nan; }, "image 0"},
      {"image scale 0", "float32", [&](MapDatabase* db) { db->images[0].map_from_frame.scale = 0; }, "scale"},
      {"group cut NaN", "float32", [&](MapDatabase* db) { db->group_cuts[1] = nan; }, "scale groups"},
      {"group cuts decreasing", "float32", [&](MapDatabase* db) { std::swap(db->group_cuts[0], db->group_cuts[2]); },
       "scale groups"},
      {"mm_per_px inf", "float32", [&](MapDatabase* db) { db->mm_per_px = inf; }, "mm_per_px"},
      {"geo anchor NaN", "float32", [&](MapDatabase* db) { db->geo_anchor->latitude_deg = nan; }, "geo anchor"},
  };
  const MapDatabase good[2] = {SmallDatabase("float32"), SmallDatabase("uint8")};
  ASSERT_GE(good[0].group_cuts.size(), 3u);
  for (const Case& c : cases) {
    SCOPED_TRACE(c.name);
    MapDatabase db = good[std::string(c.encoding) == "uint8" ? 1 : 0];
    db.descriptors = db.descriptors.clone();
    db.basis.mean = db.basis.mean.clone();
    db.basis.components = db.basis.components.clone();
    c.spoil(&db);
    const std::string path = D("hostile.mgpsdb");
    WriteMapDatabase(path, db);
    ExpectRejected([&] { ReadMapDatabase(path); }, path, c.message);
  }
  // Group offsets the writer cannot hold (it counts each image's features per group): patched
  // into a good file's bytes.
  WriteMapDatabase(D("good.mgpsdb"), good[0]);
  const std::string payload = ReadBinaryFile(D("good.mgpsdb"), "MGPSMPDB", 6, 6);
  const size_t groups_at = PoseBlock(payload, good[0]) - [&] {
    size_t images = 0;
    for (const DatabaseImage& im : good[0].images) images += 4 + im.path.size() + 32;
    return images + good[0].group_begin.size() * 4;
  }();
  std::vector<uint32_t> begin(good[0].group_begin.size());
  std::memcpy(begin.data(), payload.data() + groups_at, begin.size() * 4);
  ASSERT_EQ(begin, good[0].group_begin);
  for (int spoil = 0; spoil < 2; ++spoil) {
    std::vector<uint32_t> b = begin;
    spoil == 0 ? std::swap(b[1], b[3]) : (void)(b.back() -= 1);  // not monotone; short of the features
    std::string bad = payload;
    std::memcpy(&bad[groups_at], b.data(), b.size() * 4);
    WriteBinaryFile(D("groups.mgpsdb"), "MGPSMPDB", 6, bad);
    ExpectRejected([&] { ReadMapDatabase(D("groups.mgpsdb")); }, D("groups.mgpsdb"), "scale groups");
  }
  // The unspoilt ones still load (the cases above fail for their value, not the set-up).
  for (const MapDatabase& db : good) {
    WriteMapDatabase(D("fine.mgpsdb"), db);
    EXPECT_NO_THROW(ReadMapDatabase(D("fine.mgpsdb")));
  }
}

TEST_F(DatabaseFiles, UnknownHeaderFlagsAreRefused) {
  WriteMapDatabase(D("map.mgpsdb"), SmallDatabase("uint8"));
  std::string bytes = ReadFileBytes(D("map.mgpsdb"));
  bytes[12] = 1;  // flags, bytes 12..15 of the header (not covered by the payload checksum)
  WriteFileAtomic(D("flags.mgpsdb"), bytes);
  ExpectRejected([&] { ReadMapDatabase(D("flags.mgpsdb")); }, D("flags.mgpsdb"), "unknown header flags");
  FeatureSet f;
  f.keypoints.push_back({1, 2, 0.5f, 3, 0.1f});
  f.descriptors = RandomDescriptors(1, 3);
  WriteFeatures(D("a.feat"), f);
  std::string feat = ReadFileBytes(D("a.feat"));
  feat[15] = static_cast<char>(0x80);
  WriteFileAtomic(D("flags.feat"), feat);
  ExpectRejected([&] { ReadFeatures(D("flags.feat")); }, D("flags.feat"), "unknown header flags");
}

TEST_F(DatabaseFiles, FeatFilesWithHostileKeypointsAreRefused) {
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const std::vector<std::pair<Keypoint, const char*>> cases = {
      {{1, 2, 0.5f, 0.0f, 0.1f}, "scale"},   {{1, 2, 0.5f, -3.0f, 0.1f}, "scale"},
      {{nan, 2, 0.5f, 3.0f, 0.1f}, "non-finite"}, {{1, 2, 0.5f, nan, 0.1f}, "non-finite"},
      {{1.5e7f, 2, 0.5f, 3.0f, 0.1f}, "beyond"}, {{1, -2e7f, 0.5f, 3.0f, 0.1f}, "beyond"},
  };
  for (const auto& [bad, message] : cases) {
    FeatureSet f;
    f.keypoints = {{10, 20, 0.1f, 4, 0.2f}, bad};
    f.descriptors = RandomDescriptors(2, 4);
    WriteFeatures(D("bad.feat"), f);
    ExpectRejected([&] { ReadFeatures(D("bad.feat")); }, D("bad.feat"), message);
    ExpectRejected([&] { ReadFeatures(D("bad.feat")); }, D("bad.feat"), "keypoint 1");
  }
  // A float32 descriptor holding NaN.
  FeatureSet f;
  f.keypoints = {{10, 20, 0.1f, 4, 0.2f}};
  f.descriptors = RandomDescriptors(1, 5);
  f.descriptors.at<float>(0, 0) = -1.0f;  // forces the float32 encoding
  f.descriptors.at<float>(0, 7) = nan;
  WriteFeatures(D("nan.feat"), f);
  ExpectRejected([&] { ReadFeatures(D("nan.feat")); }, D("nan.feat"), "non-finite descriptor");
  // The empty set the extractor gives for a blank frame stays readable.
  FeatureSet empty;
  empty.descriptors = cv::Mat(0, 128, CV_32F);
  WriteFeatures(D("empty.feat"), empty);
  EXPECT_EQ(ReadFeatures(D("empty.feat")).size(), 0u);
  // So does a set without any descriptor matrix (the writer stores dim 0) ...
  WriteFeatures(D("bare.feat"), FeatureSet());
  EXPECT_EQ(ReadFeatures(D("bare.feat")).size(), 0u);
  // ... but dim 0 with keypoints is no feature file.
  std::string bytes = ReadFileBytes(D("bare.feat"));
  std::string payload = bytes.substr(kBinaryHeaderSize);
  payload[0] = 1;  // n = 1, dim stays 0
  payload += std::string(20, '\0');
  WriteBinaryFile(D("dim0.feat"), "MGPSFEAT", 1, payload);
  ExpectRejected([&] { ReadFeatures(D("dim0.feat")); }, D("dim0.feat"), "bad descriptor dimension 0");
}

TEST(LocateOptions, CellSizeIsBounded) {
  LocateOptions o;
  EXPECT_TRUE(o.Check());
  for (double cell : {1e-300, 0.5, 0.0, -50.0, 1e7, std::numeric_limits<double>::quiet_NaN(),
                      std::numeric_limits<double>::infinity()}) {
    o.vote.cell_px = cell;
    EXPECT_FALSE(o.Check()) << cell;
  }
  o.vote.cell_px = 1;
  EXPECT_TRUE(o.Check());
}

// poses.csv binds columns by name and refuses values no mapping produces, naming file and line.
TEST_F(DatabaseFiles, PosesCsvByNameAndHostileValues) {
  WriteFileAtomic(D("reordered.csv"), "# a comment\ny,theta,index,x,scale\n2.5,0.1,7,1.5,1.01\n");
  const std::vector<FramePose> p = ReadPoseTable(D("reordered.csv"));
  ASSERT_EQ(p.size(), 1u);
  EXPECT_EQ(p[0].index, 7);
  EXPECT_DOUBLE_EQ(p[0].map_from_frame.t.x(), 1.5);
  EXPECT_DOUBLE_EQ(p[0].map_from_frame.t.y(), 2.5);
  EXPECT_DOUBLE_EQ(p[0].map_from_frame.theta, 0.1);
  EXPECT_DOUBLE_EQ(p[0].scale, 1.01);
  EXPECT_EQ(p[0].region, -1);
  const std::string header = "index,x,y,theta,component,region,residual,scale\n";
  const std::string good = "0,1,2,0.1,0,-1,0.5,1\n";
  ::mgps::testing::ExpectEachRejected({
      {"index,x,theta\n0,1,2\n", "no column 'y'"},
      {header + good + "1,nan,2,0.1,0,-1,0.5,1\n", ":3"},
      {header + good + "1,1,2,inf,0,-1,0.5,1\n", "non-finite"},
      {header + good + "1,1e8,2,0.1,0,-1,0.5,1\n", "beyond"},
      {header + good + "1,1,2,0.1,0,-1,0.5,0\n", "scale"},
      {header + good + "1,1,2,0.1,0,-1,0.5,-1\n", "scale"},
      {header + good + "0,5,6,0.1,0,-1,0.5,1\n", "duplicate frame index 0 (first at line 2)"},
      {header + good + "1.5,5,6,0.1,0,-1,0.5,1\n", "whole number"},
      {header + good + "-4,5,6,0.1,0,-1,0.5,1\n", "outside"},
      {header + good + "1,5,6,0.1,0,-1,0.5\n", "expected 8 fields"},
  }, D("bad.csv"), [&] { ReadPoseTable(D("bad.csv")); });
  // Every bad value above is on line 3, and the message says so.
  WriteFileAtomic(D("bad.csv"), header + good + "1,1e8,2,0.1,0,-1,0.5,1\n");
  ExpectRejected([&] { ReadPoseTable(D("bad.csv")); }, D("bad.csv") + ":3", "x");
}

}  // namespace
}  // namespace mgps
