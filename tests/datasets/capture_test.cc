#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <iterator>
#include <tuple>
#include <fstream>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "core/error.h"
#include "core/features.h"
#include "datasets/capture.h"
#include "datasets/microgps.h"
#include "tests/numbered_capture.h"
#include "tests/test_util.h"

namespace mgps {
namespace {
namespace fs = std::filesystem;

class CaptureFiles : public ::mgps::testing::TempDirTest {
 protected:
  // A small capture with `n` noise images and truth.
  Capture MakeCapture(const fs::path& dir, int n) {
    Capture c = ::mgps::testing::NumberedCapture(dir.string(), "unit", n, 0.001);
    c.info.camera.k1 = -0.01;
    fs::create_directories(dir / "frames");
    for (const FrameRecord& f : c.frames) {
      cv::Mat image(48, 64, CV_8U);
      cv::randu(image, 0, 255);
      cv::imwrite((dir / f.file).string(), image);
    }
    WriteCapture(c);
    return c;
  }

  static void ExpectFileError(const std::string& dir, const std::string& needle) {
    try {
      ReadCapture(dir);
      FAIL() << "accepted a bad capture, expected: " << needle;
    } catch (const FileError& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  }
};

TEST_F(CaptureFiles, RoundTrip) {
  const Capture c = MakeCapture(dir_ / "cap", 3);
  const Capture r = ReadCapture(c.dir);
  ASSERT_EQ(r.frames.size(), 3u);
  EXPECT_EQ(r.info.name, "unit");
  EXPECT_EQ(r.info.camera.width, 64);
  EXPECT_DOUBLE_EQ(r.info.camera.k1, -0.01);
  ASSERT_TRUE(r.info.geo_anchor.has_value());
  EXPECT_DOUBLE_EQ(r.info.geo_anchor->azimuth_deg, 12.5);
  for (int i = 0; i < 3; ++i) {
    EXPECT_EQ(r.frames[i].file, c.frames[i].file);
    EXPECT_NEAR(r.frames[i].truth_map_from_frame.theta, 0.1 * i, 1e-9);
    EXPECT_NEAR(r.frames[i].truth_map_from_frame.t.y(), -3.5 * i, 1e-9);
    EXPECT_NEAR(r.frames[i].truth_scale, 1.0 + 0.001 * i, 1e-9);
  }
}

TEST_F(CaptureFiles, ConditionColumnsRoundTripByName) {
  Capture c = MakeCapture(dir_ / "cap", 3);
  // Without conditions the file keeps its 8 columns.
  {
    std::ifstream in(dir_ / "cap" / "frames.csv");
    std::string header;
    std::getline(in, header);
    EXPECT_EQ(header, "index,file,timestamp_us,gt_x,gt_y,gt_theta,gt_scale,occluded");
  }
  c.frames[0].occluded = 0.25;
  c.frames[0].conditions.tilt_deg = 1.25;
  c.frames[0].conditions.tilt_dir_deg = -30;
  c.frames[0].conditions.gain = 0.8;
  c.frames[0].conditions.jpeg_quality = 42;
  c.frames[0].conditions.occluder_fraction = 0.125;
  c.frames[1].conditions.motion_blur_px = 7.5;
  c.frames[1].conditions.light_x = 10.5;
  WriteCapture(c);
  {
    std::ifstream in(dir_ / "cap" / "frames.csv");
    std::string header;
    std::getline(in, header);
    std::string expected = "index,file,timestamp_us,gt_x,gt_y,gt_theta,gt_scale,occluded";
    for (const ConditionColumn& k : ConditionColumns()) expected += std::string(",") + k.name;
    EXPECT_EQ(header, expected);
  }
  const Capture r = ReadCapture(c.dir);
  ASSERT_EQ(r.frames.size(), 3u);
  for (size_t i = 0; i < 3; ++i) {
    for (const ConditionColumn& k : ConditionColumns()) {
      const double want = c.frames[i].conditions.*k.field, got = r.frames[i].conditions.*k.field;
      if (std::isnan(want)) {
        EXPECT_TRUE(std::isnan(got)) << k.name << " of frame " << i;
      } else {
        EXPECT_DOUBLE_EQ(got, want) << k.name << " of frame " << i;
      }
    }
  }
  EXPECT_DOUBLE_EQ(r.frames[0].occluded, 0.25);
  EXPECT_TRUE(r.frames[0].conditions.Any());
  EXPECT_FALSE(r.frames[2].conditions.Any());
  EXPECT_NEAR(r.frames[2].truth_map_from_frame.t.x(), 20.0, 1e-9);

  // Columns are bound by name: another order, unknown columns, some columns missing.
  std::ofstream(dir_ / "cap" / "frames.csv")
      << "# a comment\n"
      << "file,extra,index,gt_theta,gt_y,gt_x,timestamp_us,defocus_px,occluded,tilt_deg\n"
      << "frames/f0.png,zz,0,0.5,-2,3,100,2.5,,1.5\n"
      << "frames/f1.png,yy,1,,,,200,,0.1,\n";
  const Capture o = ReadCapture(c.dir);
  ASSERT_EQ(o.frames.size(), 2u);
  EXPECT_EQ(o.frames[0].file, "frames/f0.png");
  EXPECT_EQ(o.frames[0].timestamp_us, 100);
  EXPECT_TRUE(o.frames[0].has_truth);
  EXPECT_DOUBLE_EQ(o.frames[0].truth_map_from_frame.t.x(), 3.0);
  EXPECT_DOUBLE_EQ(o.frames[0].truth_map_from_frame.t.y(), -2.0);
  EXPECT_DOUBLE_EQ(o.frames[0].truth_map_from_frame.theta, 0.5);
  EXPECT_DOUBLE_EQ(o.frames[0].truth_scale, 1.0);
  EXPECT_DOUBLE_EQ(o.frames[0].conditions.defocus_px, 2.5);
  EXPECT_DOUBLE_EQ(o.frames[0].conditions.tilt_deg, 1.5);
  EXPECT_TRUE(std::isnan(o.frames[0].conditions.gain));
  EXPECT_LT(o.frames[0].occluded, 0);
  EXPECT_FALSE(o.frames[1].has_truth);
  EXPECT_DOUBLE_EQ(o.frames[1].occluded, 0.1);
  EXPECT_FALSE(o.frames[1].conditions.Any());

  // An old file: no condition columns, and a file with no header line at all.
  std::ofstream(dir_ / "cap" / "frames.csv")
      << "index,file,timestamp_us,gt_x,gt_y,gt_theta,gt_scale,occluded\n0,frames/f0.png,0,1,2,0.1,1.01,0.3\n";
  const Capture old = ReadCapture(c.dir);
  EXPECT_DOUBLE_EQ(old.frames[0].truth_scale, 1.01);
  EXPECT_DOUBLE_EQ(old.frames[0].occluded, 0.3);
  EXPECT_FALSE(old.frames[0].conditions.Any());
  std::ofstream(dir_ / "cap" / "frames.csv") << "0,frames/f0.png,5,1,2,0.1\n";
  const Capture bare = ReadCapture(c.dir);
  EXPECT_EQ(bare.frames[0].timestamp_us, 5);
  EXPECT_DOUBLE_EQ(bare.frames[0].truth_map_from_frame.t.y(), 2.0);
  // A header without the required columns is rejected.
  std::ofstream(dir_ / "cap" / "frames.csv") << "index,path,timestamp_us\n0,frames/f0.png,0\n";
  ExpectFileError(c.dir, "index, file and timestamp_us");
}

TEST_F(CaptureFiles, BadCapturesAreRejectedWithTheFileNamed) {
  ExpectFileError((dir_ / "nowhere").string(), "does not exist");
  const Capture c = MakeCapture(dir_ / "cap", 2);
  fs::remove(dir_ / "cap" / "frames" / "f1.png");
  ExpectFileError(c.dir, "f1.png");
  MakeCapture(dir_ / "cap", 2);
  std::ofstream(dir_ / "cap" / "frames.csv") << "index,file,timestamp_us\n";
  ExpectFileError(c.dir, "no frames");
  std::ofstream(dir_ / "cap" / "frames.csv") << "index,file,timestamp_us\n0,frames/f0.png,0\n0,frames/f1.png,5\n";
  ExpectFileError(c.dir, "duplicate frame index");
  std::ofstream(dir_ / "cap" / "frames.csv") << "index,file,timestamp_us,gt_x,gt_y,gt_theta\n0,frames/f0.png,0,1,zz,0\n";
  ExpectFileError(c.dir, "frames.csv:2");
  std::ofstream(dir_ / "cap" / "capture.json") << "{ not json";
  ExpectFileError(c.dir, "malformed JSON");
  std::ofstream(dir_ / "cap" / "capture.json") << R"({"format": "something-else", "version": 1})";
  ExpectFileError(c.dir, "not an mgps capture");
  std::ofstream(dir_ / "cap" / "capture.json")
      << R"({"format": "mgps-capture", "version": 1, "camera": {"width": 64}})";
  ExpectFileError(c.dir, "bad camera");
}

// capture.json values a camera cannot have are refused naming the file: infinite or absurd
// intrinsics, a frame side beyond 10^5 px, a geo anchor off the Earth.
TEST_F(CaptureFiles, CaptureJsonHostileValuesAreRefused) {
  const Capture c = MakeCapture(dir_ / "cap", 2);
  const fs::path json = dir_ / "cap" / "capture.json";
  std::ifstream in(json);
  const std::string good((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  auto with = [&](const std::string& field, const std::string& value) {
    // Replaces the number after "field": in the good file.
    const size_t at = good.find("\"" + field + "\":");
    EXPECT_NE(at, std::string::npos) << field;
    const size_t begin = good.find_first_of("-0123456789", at + field.size() + 3);
    const size_t end = good.find_first_of(",}\n", begin);
    std::ofstream(json) << good.substr(0, begin) + value + good.substr(end);
  };
  for (const auto& [field, value, what] : std::vector<std::tuple<std::string, std::string, std::string>>{
           {"fx", "1e300", "fx, fy"},
           {"width", "1000000", "a side beyond 100000 px"},
           {"cx", "-1e12", "cx, cy"},
           {"mm_per_px", "1e9", "mm_per_px"},
           {"height_mm", "1e300", "height_mm"},
           {"latitude_deg", "95", "geo_anchor out of range"},
           {"azimuth_deg", "1e300", "geo_anchor out of range"}}) {
    with(field, value);
    ExpectFileError(c.dir, what);
    ExpectFileError(c.dir, "capture.json");
  }
  std::ofstream(json) << good;
  EXPECT_NO_THROW(ReadCapture(c.dir));
}

// frames.csv binds its columns by the header's names: a reordered header is read right, a
// missing required column is refused, and values no capture holds are refused with file:line.
TEST_F(CaptureFiles, FramesCsvColumnsByNameAndHostileValues) {
  const Capture c = MakeCapture(dir_ / "cap", 2);
  const fs::path csv = dir_ / "cap" / "frames.csv";
  // gt_x and gt_y swapped (and index moved): the header says so, the values follow it.
  std::ofstream(csv) << "file,index,timestamp_us,gt_y,gt_x,gt_theta,gt_scale,motion_blur_px\n"
                     << "frames/f0.png,0,100,-7.5,12.25,0.3,1.02,1.5\n"
                     << "frames/f1.png,1,200,8,-9,0,1,\n";
  const Capture r = ReadCapture(c.dir);
  ASSERT_EQ(r.frames.size(), 2u);
  EXPECT_EQ(r.frames[0].index, 0);
  EXPECT_EQ(r.frames[0].timestamp_us, 100);
  EXPECT_DOUBLE_EQ(r.frames[0].truth_map_from_frame.t.x(), 12.25);
  EXPECT_DOUBLE_EQ(r.frames[0].truth_map_from_frame.t.y(), -7.5);
  EXPECT_DOUBLE_EQ(r.frames[0].truth_scale, 1.02);
  EXPECT_DOUBLE_EQ(r.frames[0].conditions.motion_blur_px, 1.5);
  EXPECT_TRUE(std::isnan(r.frames[1].conditions.motion_blur_px));  // optional, empty
  EXPECT_TRUE(std::isnan(r.frames[0].conditions.tilt_deg));        // optional, absent
  EXPECT_DOUBLE_EQ(r.frames[1].truth_map_from_frame.t.x(), -9.0);

  const std::string header = "index,file,timestamp_us,gt_x,gt_y,gt_theta,gt_scale,occluded\n";
  const std::string good = "0,frames/f0.png,0,1,2,0.1,1,\n";
  ::mgps::testing::ExpectEachRejected({
      {"index,timestamp_us,gt_x,gt_y,gt_theta\n0,0,1,2,0.1\n", "no column 'file'"},
      {"index,file,gt_x,gt_y,gt_theta\n0,frames/f0.png,1,2,0.1\n", "no column 'timestamp_us'"},
      {"index,file,timestamp_us,gt_x,gt_theta\n0,frames/f0.png,0,1,0.1\n", "no column 'gt_y'"},
      {header + good + "1,frames/f1.png,5,nan,2,0.1,1,\n", "frames.csv:3"},
      {header + good + "1,frames/f1.png,5,nan,2,0.1,1,\n", "gt_x"},
      {header + good + "1,frames/f1.png,5,1,inf,0.1,1,\n", "non-finite"},
      {header + good + "1,frames/f1.png,5,1e8,2,0.1,1,\n", "beyond"},
      {header + good + "1,frames/f1.png,5,1,-1e8,0.1,1,\n", "frames.csv:3"},
      {header + good + "1,frames/f1.png,5,1,2,0.1,0,\n", "gt_scale"},
      {header + good + "1,frames/f1.png,5,1,2,0.1,-2,\n", "gt_scale"},
      {header + good + "1,frames/f1.png,5,1,2,0.1,nan,\n", "frames.csv:3"},
      {header + good + "0,frames/f1.png,5,1,2,0.1,1,\n", "duplicate frame index 0 (first at line 2)"},
      {header + good + "0,frames/f1.png,5,1,2,0.1,1,\n", "frames.csv:3"},
      {header + good + "1e12,frames/f1.png,5,1,2,0.1,1,\n", "outside"},
      {header + good + "1,frames/f1.png,5,1,2,0.1,1\n", "expected 8 fields"},
      {header + good + "1,frames/f1.png,5,1,2,0.1,1,2\n", "occluded"},
  }, csv.string(), [&] { ReadCapture(c.dir); });
}

TEST_F(CaptureFiles, MicroGpsDatabaseRejectsHostileValuesWithTheLine) {
  const std::string path = (dir_ / "database.txt").string();
  const std::string good = "database/a.pgm\n1 0 5 0 1 6 0 0 1\n\n";
  for (const char* bad : {"1 0 nan 0 1 6 0 0 1", "1 0 5 0 1 inf 0 0 1", "1 0 1e8 0 1 6 0 0 1",
                                 "1 0 5 0 1 -2e7 0 0 1", "1 0 5 0 1 6x 0 0 1"}) {
    SCOPED_TRACE(bad);
    std::ofstream(path) << good << "database/b.pgm\n" << bad << "\n";
    try {
      ReadMicroGpsDatabase(path);
      ADD_FAILURE() << "accepted " << bad;
    } catch (const FileError& e) {
      EXPECT_NE(std::string(e.what()).find(path + ":5"), std::string::npos) << e.what();
    }
  }
  std::ofstream(path) << good;
  EXPECT_EQ(ReadMicroGpsDatabase(path).size(), 1u);
}

TEST_F(CaptureFiles, MicroGpsDatabaseRoundTrip) {
  std::vector<MicroGpsImage> images;
  for (int i = 0; i < 5; ++i)
    images.push_back({"database/frame" + std::to_string(i) + ".pgm", Rigid2(0.7 * i - 1, 1234.5 * i, -77.25 * i)});
  const std::string path = (dir_ / "database.txt").string();
  WriteMicroGpsDatabase(path, images);
  const std::vector<MicroGpsImage> read = ReadMicroGpsDatabase(path);
  ASSERT_EQ(read.size(), images.size());
  for (size_t i = 0; i < images.size(); ++i) {
    EXPECT_EQ(read[i].path, images[i].path);
    EXPECT_NEAR(AngleDistance(read[i].map_from_frame.theta, images[i].map_from_frame.theta), 0, 1e-9);
    EXPECT_NEAR((read[i].map_from_frame.t - images[i].map_from_frame.t).norm(), 0, 1e-6);
  }
  const std::string list = (dir_ / "seq.test").string();
  WriteTestList(list, {"sequence1/a.pgm", "sequence1/b.pgm"});
  EXPECT_EQ(ReadTestList(list), (std::vector<std::string>{"sequence1/a.pgm", "sequence1/b.pgm"}));
}

TEST_F(CaptureFiles, MicroGpsDatabaseRejectsBadFiles) {
  const std::string path = (dir_ / "database.txt").string();
  std::ofstream(path) << "database/a.pgm\n1 0 0 0 1 0 0 0 1\ndatabase/b.pgm\n";
  EXPECT_THROW(ReadMicroGpsDatabase(path), FileError);
  std::ofstream(path) << "database/a.pgm\n1 0 0 0 1 0\n";
  EXPECT_THROW(ReadMicroGpsDatabase(path), FileError);
  std::ofstream(path) << "database/a.pgm\n2 0 0 0 2 0 0 0 1\n";
  EXPECT_THROW(ReadMicroGpsDatabase(path), FileError);
  std::ofstream(path) << "database/a.pgm\n1 0 0 0 1 0 1 0 1\n";
  EXPECT_THROW(ReadMicroGpsDatabase(path), FileError);
  EXPECT_THROW(ReadMicroGpsDatabase((dir_ / "missing.txt").string()), FileError);
}

TEST_F(CaptureFiles, MicroGpsFeatureFilesRoundTripAndRejectTruncation) {
  FeatureSet f;
  f.descriptors.create(4, 16, CV_32F);
  cv::randu(f.descriptors, -1, 1);
  for (int i = 0; i < 4; ++i) f.keypoints.push_back({1.f * i, 2.f * i, 0.5f, 3.f, 0.01f});
  const std::string path = (dir_ / "f.bin").string();
  WriteMicroGpsFeatures(path, f);
  const FeatureSet g = ReadMicroGpsFeatures(path);
  ASSERT_EQ(g.size(), 4u);
  EXPECT_EQ(g.dim(), 16);
  EXPECT_EQ(cv::norm(g.descriptors - f.descriptors), 0.0);
  EXPECT_EQ(g.keypoints[3].y, 6.f);
  fs::resize_file(path, fs::file_size(path) - 4);
  EXPECT_THROW(ReadMicroGpsFeatures(path), FileError);
  std::ofstream(path, std::ios::binary) << "xx";
  EXPECT_THROW(ReadMicroGpsFeatures(path), FileError);
}

TEST_F(CaptureFiles, MicroGpsImportExportPreservesPosesAndPaths) {
  const Capture c = MakeCapture(dir_ / "cap", 4);
  ExportMicroGpsOptions e;
  e.capture = c.dir;
  e.test_capture = c.dir;
  e.out = (dir_ / "microgps").string();
  ExportMicroGps(e);
  const auto db = ReadMicroGpsDatabase((dir_ / "microgps" / "database.txt").string());
  ASSERT_EQ(db.size(), 4u);
  EXPECT_EQ(db[2].path, "database/f2.png");
  EXPECT_TRUE(fs::exists(dir_ / "microgps" / db[2].path));
  ImportMicroGpsOptions im;
  im.root = e.out;
  im.out = (dir_ / "imported").string();
  const Capture back = ImportMicroGps(im);
  ASSERT_EQ(back.frames.size(), 4u);
  EXPECT_EQ(back.info.truth_source, "microgps-database");
  for (int i = 0; i < 4; ++i) {
    EXPECT_NEAR((back.frames[i].truth_map_from_frame.t - c.frames[i].truth_map_from_frame.t).norm(), 0, 1e-6);
    EXPECT_NEAR(back.frames[i].truth_map_from_frame.theta, c.frames[i].truth_map_from_frame.theta, 1e-9);
  }
  const Capture reread = ReadCapture(im.out);
  EXPECT_EQ(reread.frames[3].file, "images/f3.png");
  // The test list imports as a test session without poses.
  im.test_list = "sequence_unit.test";
  im.out = (dir_ / "imported_test").string();
  const Capture test = ImportMicroGps(im);
  EXPECT_EQ(test.frames.size(), 4u);
  EXPECT_EQ(test.info.session, "test");
  EXPECT_FALSE(test.frames[0].has_truth);
}

}  // namespace
}  // namespace mgps
