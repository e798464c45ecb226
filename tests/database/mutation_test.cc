// A seeded mutation harness over every file mgps reads: a valid file of each kind (.mgpsdb,
// .feat, .pca, frames.csv with capture.json, poses.csv, database.txt) is damaged in many seeded
// ways (bit flips, truncations, byte edits with the header's checksum recomputed so that only
// the value checks stand between the bytes and the stages, text edits putting NaN, huge numbers,
// quotes and broken lines into cells), and every case must end in a FileError naming the file,
// or in a result that the next stage can use without crashing (a database that still answers a
// query, features whose values are finite). A crash or hang fails the test binary; a foreign
// exception type (std::invalid_argument, cv::Exception, a JSON exception) fails the case.
// `make test-asan` runs this under AddressSanitizer and UBSan.
#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include <unistd.h>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/binary_io.h"
#include "core/error.h"
#include "core/features.h"
#include "database/localizer.h"
#include "database/map_database.h"
#include "database/pca.h"
#include "datasets/capture.h"
#include "datasets/microgps.h"
#include "datasets/pose_table.h"
#include "tests/database/random_features.h"
#include "tests/numbered_capture.h"
#include "tests/test_util.h"

namespace mgps {
namespace {
namespace fs = std::filesystem;

constexpr int kCasesPerKind = 500;

cv::Mat UnitDescriptors(int n, uint64_t seed) { return ::mgps::testing::RandomUnitDescriptors(n, seed, 5, 2.0f); }

FeatureSet RandomFeatures(int n, uint64_t seed) {
  FeatureSet f;
  f.descriptors = UnitDescriptors(n, seed);
  f.keypoints = ::mgps::testing::RandomKeypoints(n, seed + 1, 320, 256, 30);
  return f;
}

// How one damaged file came out.
struct Outcome {
  size_t accepted = 0;
  size_t refused = 0;
};

class Mutations : public ::mgps::testing::TempDirTest {
 protected:
  std::string D(const std::string& name) const { return Path(name); }

  static void Write(const std::string& path, const std::string& bytes) {
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  }

  // Runs `read` on each of kCasesPerKind damaged copies of `original` written to `path`
  // (`mutate` makes the copy from the case's generator); `read` throws FileError or checks
  // what it got. Returns the counts; fails the test on any other exception.
  Outcome Run(const std::string& kind, const std::string& path, const std::string& original,
              const std::function<std::string(std::mt19937_64&, const std::string&)>& mutate,
              const std::function<void()>& read, const std::string& named = "") {
    Outcome o;
    for (int c = 0; c < kCasesPerKind; ++c) {
      std::mt19937_64 rng(1000003ull * (c + 1) + std::hash<std::string>()(kind));
      Write(path, mutate(rng, original));
      try {
        read();
        ++o.accepted;
      } catch (const FileError& e) {
        ++o.refused;
        // The message names the file (CSV tables add ":LINE"; a capture may name the image a
        // damaged frames.csv lists, in its folder).
        EXPECT_EQ(e.path().rfind(named.empty() ? path : named, 0), 0u) << kind << " case " << c << ": " << e.what();
        EXPECT_GT(e.problem().size(), 3u) << kind << " case " << c;
      } catch (const std::exception& e) {
        ADD_FAILURE() << kind << " case " << c << ": not a FileError naming the file: " << e.what();
      }
    }
    std::cout << kind << ": " << o.refused << " refused, " << o.accepted << " read back\n";
    return o;
  }

};

// Values that break naive readers, as 4 or 8 bytes.
std::string HostileBytes(std::mt19937_64& rng) {
  const float floats[] = {std::nanf(""), INFINITY, -INFINITY, 3e38f, -3e38f, 0.0f, -0.0f, 1e-40f, -1.0f};
  const uint32_t ints[] = {0u, 1u, 0x7fffffffu, 0x80000000u, 0xffffffffu, 0xfffffffeu, 255u, 4097u, 1u << 20};
  std::string s(4, '\0');
  if (rng() % 2) {
    std::memcpy(&s[0], &floats[rng() % (sizeof(floats) / sizeof(floats[0]))], 4);
  } else {
    std::memcpy(&s[0], &ints[rng() % (sizeof(ints) / sizeof(ints[0]))], 4);
  }
  if (rng() % 4 == 0) {
    const double d[] = {std::nan(""), INFINITY, 1e308, -1e308, 0.0, 1e-320};
    s.resize(8);
    std::memcpy(&s[0], &d[rng() % 6], 8);
  }
  return s;
}

// A binary file damaged: a flip of 1-4 bits, a truncation, or an edit of the payload (bytes
// overwritten with hostile values, mostly near its start where the counts are, or bytes
// inserted or deleted) with the header's size and checksum made right again.
std::string MutateBinary(std::mt19937_64& rng, const std::string& original) {
  std::string s = original;
  const int kind = static_cast<int>(rng() % 4);
  if (kind == 0) {
    const int flips = 1 + static_cast<int>(rng() % 4);
    for (int i = 0; i < flips; ++i) s[rng() % s.size()] ^= static_cast<char>(1u << (rng() % 8));
    return s;
  }
  if (kind == 1) {
    s.resize(rng() % s.size());
    return s;
  }
  std::string payload = s.substr(kBinaryHeaderSize);
  const int edits = 1 + static_cast<int>(rng() % 3);
  for (int e = 0; e < edits && !payload.empty(); ++e) {
    const size_t near = std::min<size_t>(payload.size(), 160);
    size_t at = rng() % 2 ? rng() % near : rng() % payload.size();
    if (kind == 2) {
      const std::string v = HostileBytes(rng);
      for (size_t k = 0; k < v.size() && at + k < payload.size(); ++k) payload[at + k] = v[k];
    } else if (rng() % 2) {
      payload.insert(at, std::string(1 + rng() % 8, static_cast<char>(rng())));
    } else {
      payload.erase(at, 1 + rng() % 8);
    }
  }
  const uint64_t size = payload.size(), sum = Fnv1a64(payload.data(), payload.size());
  std::memcpy(&s[16], &size, 8);
  std::memcpy(&s[24], &sum, 8);
  return s.substr(0, kBinaryHeaderSize) + payload;
}

// A text file damaged: bytes flipped, truncated, a cell replaced by a hostile token, a line
// duplicated, removed or split, a very long line.
std::string MutateText(std::mt19937_64& rng, const std::string& original) {
  static const char* tokens[] = {"nan", "inf", "-inf", "1e308", "-1e400", "99999999999999999999", "-1", "", "\"",
                                 "\"a,b\"", ",", "0x10", "1.5", "  ", "1e7", "10000001", "NaN,NaN", "\n", "#", "\xff\xfe"};
  std::string s = original;
  switch (rng() % 5) {
    case 0: {
      const int flips = 1 + static_cast<int>(rng() % 3);
      for (int i = 0; i < flips; ++i) s[rng() % s.size()] = static_cast<char>(rng() % 256);
      return s;
    }
    case 1:
      s.resize(rng() % s.size());
      return s;
    case 2: {
      // Replace the cell (between separators) around a random position.
      const size_t at = rng() % s.size();
      size_t a = s.find_last_of(",\n \"", at);
      a = a == std::string::npos ? 0 : a + 1;
      size_t b = s.find_first_of(",\n \"", at);
      if (b == std::string::npos) b = s.size();
      if (a > b) a = b;
      return s.substr(0, a) + tokens[rng() % (sizeof(tokens) / sizeof(tokens[0]))] + s.substr(b);
    }
    case 3: {
      std::vector<std::string> lines;
      std::stringstream in(s);
      for (std::string l; std::getline(in, l);) lines.push_back(l);
      if (lines.empty()) return s;
      const size_t i = rng() % lines.size();
      const int op = static_cast<int>(rng() % 3);
      if (op == 0) lines.insert(lines.begin() + i, lines[i]);
      if (op == 1) lines.erase(lines.begin() + i);
      if (op == 2) lines[i] = lines[i].substr(0, lines[i].size() / 2);
      std::string out;
      for (const std::string& l : lines) out += l + "\n";
      return out;
    }
    default:
      return s + std::string(100000, '9') + "\n";
  }
}

TEST_F(Mutations, MapDatabaseFiles) {
  const PcaBasis basis = TrainPca(UnitDescriptors(400, 1), 16);
  std::vector<DatabaseSource> sources;
  for (int i = 0; i < 4; ++i) sources.push_back({"frames/f" + std::to_string(i) + ".png", Sim2(1.0, 0.2 * i, Eigen::Vector2d(90.0 * i, 40.0 * i))});
  BuildDbOptions b;
  b.features_per_image = 30;
  b.dims = 16;
  b.threads = 1;
  MapDatabase db = BuildMapDatabase(sources, [&](size_t i) { return RandomFeatures(60, 10 + i); }, basis, b);
  db.frame_width = 320;
  db.frame_height = 256;
  db.name = "mutation";
  db.geo_anchor = GeoAnchor{40.35, -74.65, 30.0, 12.5};
  db.sift = SiftOptions();
  db.repeated.assign(db.features.size(), 0);
  db.repeated[3] = 1;
  const std::string path = D("map.mgpsdb");
  WriteMapDatabase(path, db);
  const std::string original = ReadFileBytes(path);
  const FeatureSet query = RandomFeatures(80, 99);
  const Outcome o = Run("mgpsdb", path, original, MutateBinary, [&] {
    const MapDatabase m = ReadMapDatabase(path);
    // What was accepted must serve the localizer.
    const Localizer localizer(m, LocateOptions());
    const LocateResult r = localizer.Locate(query);
    if (r.localized) {
      EXPECT_TRUE(std::isfinite(r.map_from_frame.t.x()) && std::isfinite(r.map_from_frame.theta));
    }
  });
  EXPECT_GT(o.refused, kCasesPerKind / 2u);
}

TEST_F(Mutations, MapDatabasesThroughTheProgram) {
  // A process-level check: `mgps locate` on damaged databases exits 0 (read and used) or 1
  // (refused, naming the file), never by a signal.
  const PcaBasis basis = TrainPca(UnitDescriptors(400, 1), 16);
  std::vector<DatabaseSource> sources;
  for (int i = 0; i < 3; ++i) sources.push_back({"f" + std::to_string(i) + ".png", Sim2(1.0, 0.1 * i, Eigen::Vector2d(50.0 * i, 0))});
  BuildDbOptions b;
  b.features_per_image = 30;
  b.threads = 1;
  MapDatabase db = BuildMapDatabase(sources, [&](size_t i) { return RandomFeatures(60, 30 + i); }, basis, b);
  db.frame_width = 320;
  db.frame_height = 256;
  const std::string path = D("cli.mgpsdb");
  WriteMapDatabase(path, db);
  const std::string original = ReadFileBytes(path);
  cv::Mat query(256, 320, CV_8U);
  cv::randu(query, 0, 255);
  cv::GaussianBlur(query, query, cv::Size(0, 0), 1.2);
  cv::imwrite(D("query.png"), query);
  int refused = 0;
  for (int c = 0; c < 12; ++c) {  // each run starts the program (about a second here)
    std::mt19937_64 rng(77 + c);
    Write(path, MutateBinary(rng, original));
    const ::mgps::testing::RunResult r =
        ::mgps::testing::RunMgps("locate --quiet --db " + path + " --image " + D("query.png") + " --out " + D("r.csv"));
    EXPECT_TRUE(r.exit_code == 0 || r.exit_code == 1) << "case " << c << ": exit " << r.exit_code << "\n" << r.output;
    if (r.exit_code == 1) {
      ++refused;
      EXPECT_NE(r.output.find(path + ": "), std::string::npos) << r.output;
    }
  }
  EXPECT_GT(refused, 6);
}

TEST_F(Mutations, SiftSettingsOfADatabaseAreBounded) {
  // What the harness found: a recorded downscale of 1e-320 passed "> 0" and made locate divide
  // by it. Every setting a database carries to SIFT is bounded now.
  const PcaBasis basis = TrainPca(UnitDescriptors(200, 1), 8);
  BuildDbOptions b;
  b.features_per_image = 10;
  b.dims = 8;
  b.threads = 1;
  MapDatabase db = BuildMapDatabase({{"f.png", Sim2()}}, [&](size_t) { return RandomFeatures(20, 3); }, basis, b);
  const std::string path = D("sift.mgpsdb");
  for (const auto& edit : std::vector<std::function<void(SiftOptions*)>>{
           [](SiftOptions* s) { s->downscale = 1e-320; }, [](SiftOptions* s) { s->octave_layers = 1 << 30; },
           [](SiftOptions* s) { s->sigma = 1e300; }, [](SiftOptions* s) { s->contrast_threshold = INFINITY; },
           [](SiftOptions* s) { s->edge_threshold = 1e300; }}) {
    SiftOptions s;
    edit(&s);
    db.sift = s;
    WriteMapDatabase(path, db);
    try {
      ReadMapDatabase(path);
      ADD_FAILURE() << DescribeSift(s) << " accepted";
    } catch (const FileError& e) {
      EXPECT_NE(std::string(e.what()).find("invalid SIFT settings"), std::string::npos) << e.what();
    }
  }
  db.sift = SiftOptions();
  WriteMapDatabase(path, db);
  EXPECT_NO_THROW(ReadMapDatabase(path));
}

TEST_F(Mutations, FeatureFiles) {
  FeatureSet f = RandomFeatures(40, 5);
  const std::string path = D("frame.feat");
  WriteFeatures(path, f, 1234);
  const std::string uint8 = ReadFileBytes(path);
  const auto read = [&] {
    (void)InspectFeatureFile(path);  // the features stage's cheap look must not crash either
    const FeatureSet r = ReadFeatures(path);
    ASSERT_EQ(static_cast<size_t>(r.descriptors.rows), r.size());
    EXPECT_TRUE(r.descriptors.empty() || cv::checkRange(r.descriptors));
    for (const Keypoint& k : r.keypoints) EXPECT_EQ(KeypointProblem(k), "");
  };
  Run("feat uint8", path, uint8, MutateBinary, read);
  // Float descriptors (a descriptor other than SIFT's).
  f.descriptors *= -1.0;
  WriteFeatures(path, f);
  Run("feat float32", path, ReadFileBytes(path), MutateBinary, read);
}

TEST_F(Mutations, PcaFiles) {
  const std::string path = D("basis.pca");
  WritePcaBasis(path, TrainPca(UnitDescriptors(300, 2), 24));
  const FeatureSet f = RandomFeatures(10, 3);
  Run("pca", path, ReadFileBytes(path), MutateBinary, [&] {
    const PcaBasis b = ReadPcaBasis(path);
    if (b.input_dim() != 128) return;  // a basis of other descriptors: valid, not for SIFT
    const cv::Mat p = b.Project(f.descriptors, std::min(8, b.max_dims()));
    EXPECT_TRUE(cv::checkRange(p));
  });
}

TEST_F(Mutations, CaptureFiles) {
  Capture c = ::mgps::testing::NumberedCapture(D("capture"), "mutation", 6, 0.01);
  for (FrameRecord& f : c.frames) f.occluded = 0.1;
  WriteCapture(c);
  fs::create_directories(fs::path(c.dir) / "frames");
  for (const FrameRecord& f : c.frames) Write(c.ImagePath(f), "png");  // only their existence is read
  const auto read = [&] {
    const Capture r = ReadCapture(c.dir);
    ASSERT_FALSE(r.frames.empty());
    for (const FrameRecord& f : r.frames) {
      EXPECT_TRUE(std::isfinite(f.truth_map_from_frame.theta) && std::isfinite(f.truth_scale));
      EXPECT_TRUE(fs::exists(r.ImagePath(f)));
    }
    EXPECT_TRUE(r.info.camera.width > 0 && std::isfinite(r.info.camera.fx));
  };
  const std::string frames = (fs::path(c.dir) / "frames.csv").string();
  const std::string json = (fs::path(c.dir) / "capture.json").string();
  const std::string frames_bytes = ReadFileBytes(frames), json_bytes = ReadFileBytes(json);
  Run("frames.csv", frames, frames_bytes, MutateText, read, c.dir);
  Write(frames, frames_bytes);
  Run("capture.json", json, json_bytes, MutateText, read);
}

TEST_F(Mutations, PoseTables) {
  std::vector<FramePose> poses;
  for (int i = 0; i < 8; ++i) {
    FramePose p;
    p.index = 3 * i;
    p.map_from_frame = Rigid2(0.3 * i - 1, 12.25 * i, -7.5 * i);
    p.component = i / 5;
    p.region = i % 2;
    p.residual = 0.25;
    p.scale = 1.0 - 0.005 * i;
    poses.push_back(p);
  }
  const std::string path = D("poses.csv");
  WritePoseTable(path, poses, {"a comment"});
  Run("poses.csv", path, ReadFileBytes(path), MutateText, [&] {
    for (const FramePose& p : ReadPoseTable(path)) {
      EXPECT_TRUE(std::isfinite(p.map_from_frame.theta) && std::abs(p.map_from_frame.t.x()) <= kMaxCoordinatePx);
      EXPECT_TRUE(p.scale > 0 && p.scale <= 100);
      EXPECT_GE(p.index, 0);
    }
  });
}

TEST_F(Mutations, MicroGpsDatabaseLists) {
  std::vector<MicroGpsImage> images;
  for (int i = 0; i < 6; ++i) images.push_back({"database/frame" + std::to_string(i) + ".pgm", Rigid2(0.4 * i, 100.0 * i, 30.0 - i)});
  const std::string path = D("database.txt");
  WriteMicroGpsDatabase(path, images);
  Run("database.txt", path, ReadFileBytes(path), MutateText, [&] {
    for (const MicroGpsImage& im : ReadMicroGpsDatabase(path)) {
      EXPECT_FALSE(im.path.empty());
      EXPECT_TRUE(std::isfinite(im.map_from_frame.theta) && std::abs(im.map_from_frame.t.y()) <= kMaxCoordinatePx);
    }
  });
}

}  // namespace
}  // namespace mgps
