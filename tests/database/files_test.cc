// .mgpsdb and .pca files: round trips, and truncated, foreign, corrupt or version-mismatched
// files rejected with a message naming the file.
#include <filesystem>
#include <fstream>
#include <random>

#include <cstring>

#include <cmath>

#include <gtest/gtest.h>

#include "core/binary_io.h"
#include "core/error.h"
#include "core/features.h"
#include "database/map_database.h"
#include "database/pca.h"
#include "datasets/pose_table.h"
#include "database/sampling.h"

namespace mgps {
namespace {
namespace fs = std::filesystem;

class DatabaseFiles : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("mgps_dbfiles_" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::string D(const std::string& name) const { return (dir_ / name).string(); }
  fs::path dir_;
};

cv::Mat RandomDescriptors(int n, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<float> u(0.0f, 1.0f);
  cv::Mat m(n, 128, CV_32F);
  for (int r = 0; r < n; ++r) {
    for (int c = 0; c < 128; ++c) m.at<float>(r, c) = u(rng) * (c % 7 == 0 ? 3.0f : 1.0f);
    cv::normalize(m.row(r), m.row(r));
  }
  return m;
}

// A small database from three fake images of 80 features each.
MapDatabase SmallDatabase(const std::string& encoding) {
  const PcaBasis basis = TrainPca(RandomDescriptors(500, 1), 32);
  std::vector<DatabaseSource> sources;
  for (int i = 0; i < 3; ++i) sources.push_back({"frames/f" + std::to_string(i) + ".png", Sim2(1.002, 0.3 * i, Eigen::Vector2d(100.0 * i, -50.0 * i))});
  BuildDbOptions o;
  o.encoding = encoding;
  o.features_per_image = 50;
  o.threads = 2;
  MapDatabase db = BuildMapDatabase(sources, [&](size_t i) {
    FeatureSet f;
    f.descriptors = RandomDescriptors(80, 10 + i);
    std::mt19937_64 rng(20 + i);
    std::uniform_real_distribution<float> u(0.0f, 1.0f);
    for (int k = 0; k < 80; ++k) f.keypoints.push_back({u(rng) * 640, u(rng) * 512, u(rng) * 6 - 3, 3 + u(rng) * 40, u(rng)});
    return f;
  }, basis, o);
  db.frame_width = 640;
  db.frame_height = 512;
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

TEST_F(DatabaseFiles, SiftSettingsTravelWithTheDatabase) {
  MapDatabase db = SmallDatabase("float32");
  ASSERT_TRUE(db.sift.has_value());
  db.sift->contrast_threshold = 0.03;
  db.sift->min_features_per_mpx = 700;
  WriteMapDatabase(D("s.mgpsdb"), db);
  const MapDatabase back = ReadMapDatabase(D("s.mgpsdb"));
  ASSERT_TRUE(back.sift.has_value());
  EXPECT_EQ(back.sift->contrast_threshold, 0.03);
  EXPECT_EQ(back.sift->min_features_per_mpx, 700);
  ExpectSame(db, back);
  // A version 1 file (no settings block) still reads, with the settings unknown: the same
  // payload without the repeat-check byte (version 3, before the descriptors) and without the
  // 65-byte block that follows the three strings.
  uint32_t version = 0;
  std::string payload = ReadBinaryFile(D("s.mgpsdb"), "MGPSMPDB", 1, 3, &version);
  EXPECT_EQ(version, 3u);
  const size_t repeat_byte = payload.size() - db.descriptors.total() * sizeof(float) - 1;
  ASSERT_EQ(payload[repeat_byte], 0);
  payload.erase(repeat_byte, 1);
  size_t at = 81;  // counts, seed, frame size, mm per px, geo anchor
  for (int i = 0; i < 3; ++i) {
    uint32_t len = 0;
    std::memcpy(&len, payload.data() + at, 4);
    at += 4 + len;
  }
  payload.erase(at, 65);
  WriteBinaryFile(D("v1.mgpsdb"), "MGPSMPDB", 1, payload);
  const MapDatabase old = ReadMapDatabase(D("v1.mgpsdb"));
  EXPECT_FALSE(old.sift.has_value());
  EXPECT_EQ(old.features.size(), db.features.size());
  EXPECT_EQ(cv::norm(old.descriptors, db.descriptors, cv::NORM_INF), 0.0);
  // A settings block that fails its checks is refused.
  std::string bad = ReadBinaryFile(D("s.mgpsdb"), "MGPSMPDB", 1, 3);
  const double nan = std::nan("");
  std::memcpy(&bad[at + 1], &nan, sizeof(double));  // downscale
  WriteBinaryFile(D("bad.mgpsdb"), "MGPSMPDB", 3, bad);
  EXPECT_THROW(ReadMapDatabase(D("bad.mgpsdb")), FileError);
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
  const std::string payload = ReadBinaryFile(D("r.mgpsdb"), "MGPSMPDB", 3, 3);
  const size_t bits = (n + 7) / 8;
  const size_t tail = 2 * db.dims * sizeof(float) + n * db.dims;  // uint8 codes and their scales
  const size_t last = payload.size() - tail - 1, flag = last - bits;
  ASSERT_EQ(payload[flag], 1);
  std::string beyond = payload;
  beyond[last] = static_cast<char>(0xff);
  WriteBinaryFile(D("beyond.mgpsdb"), "MGPSMPDB", 3, beyond);
  EXPECT_THROW(ReadMapDatabase(D("beyond.mgpsdb")), FileError);
  std::string two = payload;
  two[flag] = 2;
  WriteBinaryFile(D("two.mgpsdb"), "MGPSMPDB", 3, two);
  EXPECT_THROW(ReadMapDatabase(D("two.mgpsdb")), FileError);
  std::string cut = payload;
  cut.erase(flag + 1, 1);
  WriteBinaryFile(D("cut.mgpsdb"), "MGPSMPDB", 3, cut);
  EXPECT_THROW(ReadMapDatabase(D("cut.mgpsdb")), FileError);
}

TEST(BuildDbOptions, TheByteBudgetSetsTheFeatureCount) {
  BuildDbOptions o;
  EXPECT_EQ(o.features_per_image, 0);
  o.dims = 8;
  o.encoding = "uint8";
  EXPECT_EQ(o.FeaturesPerImage(), 4096 / 28);
  o.dims = 16;
  EXPECT_EQ(o.FeaturesPerImage(), 4096 / 36);
  o.encoding = "float32";
  EXPECT_EQ(o.FeaturesPerImage(), 4096 / 84);  // about the paper's 50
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
    EXPECT_EQ(a.group_begin[g + 1] - a.group_begin[g], 15u);  // quantile cuts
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

void ExpectRejected(const std::function<void()>& read, const std::string& path, const std::string& what) {
  try {
    read();
    ADD_FAILURE() << "accepted " << path;
  } catch (const FileError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find(path), std::string::npos) << m;
    EXPECT_NE(m.find(what), std::string::npos) << m;
  }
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
  ExpectRejected([&] { ReadPoseTable(D("bad2.csv")); }, D("bad2.csv"), "line 2");
}

}  // namespace
}  // namespace mgps
