// Reliability of the database stages end to end, through the mgps program where the exit code
// matters: one bad frame in a batch, huge, odd-sized and tiny queries, devices as the database,
// and reproducibility (build-db in two folders with 1 and 2 threads gives the same bytes; locate
// twice gives the same rows).
#include <sys/wait.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>

#include <gtest/gtest.h>

#include "core/binary_io.h"
#include "core/csv.h"
#include "core/error.h"
#include "core/image_io.h"
#include "database/stages.h"
#include "mapping/feature_stage.h"
#include "datasets/pose_table.h"
#include "simulation/synth.h"
#include "tests/database/small_map.h"
#include "tests/test_util.h"

namespace mgps {
namespace {
namespace fs = std::filesystem;

using ::mgps::testing::RunMgps;
using ::mgps::testing::RunResult;

class Batch : public ::mgps::testing::SmallMapSuite<Batch> {
 public:
  static SynthOptions MapOptions() { return ::mgps::testing::SmallMapOptions("granite", 0.12, 5, 6); }
  static constexpr bool kCheckRepeats = false;
  static constexpr const char* kName = "database_batch";

 protected:
  static std::string Db() { return D("work/map.mgpsdb"); }
};

// Rows of a results CSV by image, each as column -> cell.
std::map<std::string, std::map<std::string, std::string>> Rows(const std::string& path) {
  const CsvTable table = CsvTable::Read(path);
  std::map<std::string, std::map<std::string, std::string>> rows;
  for (const CsvRow& row : table.rows())
    for (const std::string& column : table.header()) rows[row.Text("image")][column] = row.Text(column);
  return rows;
}

TEST_F(Batch, OneBadFrameDoesNotStopTheBatch) {
  // Good frames of the test session around a corrupt image, a missing one and one of another
  // size: every row is written, the good frames are localized, the exit code says some failed.
  const Capture test = ReadCapture(D("test"));
  std::ofstream(D("test/corrupt.png")) << "\x89PNG but not really";
  cv::Mat wide(256, 321, CV_8U, cv::Scalar(0));
  cv::randu(wide, 0, 255);
  WriteImage(D("test/wide.png"), wide);
  {
    std::ofstream list(D("test/batch.test"));
    list << test.frames[0].file << "\ncorrupt.png\n" << test.frames[1].file << "\nmissing.png\nwide.png\n"
         << test.frames[2].file << "\n";
  }
  const RunResult r = RunMgps("locate --quiet --threads 2 --db " + Db() + " --list " + D("test/batch.test") +
                              " --out " + D("batch.csv"));
  EXPECT_EQ(r.exit_code, kLocateSomeFramesFailed) << r.output;
  EXPECT_NE(r.output.find(D("test/corrupt.png")), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("3 frames failed"), std::string::npos) << r.output;
  const auto rows = Rows(D("batch.csv"));
  ASSERT_EQ(rows.size(), 6u);
  EXPECT_EQ(rows.at("corrupt.png").at("localized"), "0");
  EXPECT_EQ(rows.at("corrupt.png").at("reason").rfind("unreadable image: cannot decode", 0), 0u)
      << rows.at("corrupt.png").at("reason");
  EXPECT_EQ(rows.at("corrupt.png").at("x_px"), "");
  EXPECT_EQ(rows.at("missing.png").at("reason").rfind("unreadable image: no such image file", 0), 0u);
  EXPECT_EQ(rows.at("wide.png").at("reason"), "refused image: image is 321x256 px, the map's frames are 320x256");
  int localized = 0;
  for (int i = 0; i < 3; ++i) localized += rows.at(test.frames[i].file).at("localized") == "1";
  EXPECT_GE(localized, 2);
  // The help says what the exit code means.
  EXPECT_NE(RunMgps("locate --help").output.find("3 results written but some frames failed"), std::string::npos);
  // A capture with one corrupt frame and one missing: the same.
  fs::copy(D("test"), D("test_corrupt"), fs::copy_options::recursive);
  const std::string victim = (fs::path(D("test_corrupt")) / test.frames[4].file).string();
  std::ofstream(victim, std::ios::trunc) << "garbage";
  fs::remove(fs::path(D("test_corrupt")) / test.frames[5].file);
  const RunResult c = RunMgps("locate --quiet --db " + Db() + " --capture " + D("test_corrupt") + " --out " + D("cap_bad.csv"));
  EXPECT_EQ(c.exit_code, kLocateSomeFramesFailed) << c.output;
  EXPECT_NE(c.output.find(victim), std::string::npos) << c.output;
  const auto cap_rows = Rows(D("cap_bad.csv"));
  EXPECT_EQ(cap_rows.size(), test.frames.size());
  EXPECT_EQ(cap_rows.at(test.frames[4].file).at("reason").rfind("unreadable image: ", 0), 0u);
  EXPECT_EQ(cap_rows.at(test.frames[4].file).at("correct"), "0");
  EXPECT_EQ(cap_rows.at(test.frames[5].file).at("reason").rfind("unreadable image: no such image file", 0), 0u);
  EXPECT_NE(c.output.find("2 frames failed"), std::string::npos) << c.output;
  // All good: exit 0.
  std::ofstream(D("test/good.test")) << test.frames[0].file << "\n";
  EXPECT_EQ(RunMgps("locate --quiet --db " + Db() + " --list " + D("test/good.test") + " --out " + D("good.csv")).exit_code, 0);
}

TEST_F(Batch, HugeQueryIsRefusedBeforeDecoding) {
  // A small PNG declaring 100000 x 100000 px (decoding would take 10 GB), and a real image of
  // twice the frame's sides: refused with the size, the batch goes on.
  const Capture test = ReadCapture(D("test"));
  std::string png = ReadFileBytes(test.ImagePath(test.frames[0]));
  const unsigned char big[8] = {0, 1, 0x86, 0xa0, 0, 1, 0x86, 0xa0};
  png.replace(16, 8, reinterpret_cast<const char*>(big), 8);
  WriteFileAtomic(D("test/bomb.png"), png);
  cv::Mat twice(512 + 2, 640, CV_8U, cv::Scalar(3));
  WriteImage(D("test/twice.png"), twice);
  std::ofstream(D("test/huge.test")) << "bomb.png\ntwice.png\n" << test.frames[3].file << "\n";
  const RunResult r = RunMgps("locate --quiet --db " + Db() + " --capture " + D("test") + " --out " + D("cap.csv"));
  EXPECT_EQ(r.exit_code, 0) << r.output;
  const RunResult h = RunMgps("locate --quiet --db " + Db() + " --list " + D("test/huge.test") + " --camera " + D("test") +
                              " --out " + D("huge.csv"));
  EXPECT_EQ(h.exit_code, kLocateSomeFramesFailed) << h.output;
  const auto rows = Rows(D("huge.csv"));
  ASSERT_EQ(rows.size(), 3u);
  EXPECT_EQ(rows.at("bomb.png").at("reason"),
            "refused image: image is 100000x100000 px, more than the 327680 px allowed (4 times the camera's 320x256 frames)");
  EXPECT_EQ(rows.at("twice.png").at("reason").rfind("refused image: image is 640x514 px, more than", 0), 0u)
      << rows.at("twice.png").at("reason");
  EXPECT_EQ(rows.at(test.frames[3].file).at("reason").find("image"), std::string::npos);
}

TEST_F(Batch, TinyQueryErrorNamesTheFile) {
  WriteImage(D("tiny.png"), cv::Mat(1, 1, CV_8U, cv::Scalar(9)));
  const RunResult r = RunMgps("locate --db " + Db() + " --image " + D("tiny.png") + " --out " + D("tiny.csv"));
  EXPECT_EQ(r.exit_code, kLocateSomeFramesFailed) << r.output;
  EXPECT_NE(r.output.find(D("tiny.png") + ": image is 1x1 px"), std::string::npos) << r.output;
  EXPECT_EQ(r.output.find("Assertion"), std::string::npos) << r.output;
  // A database that does not know its frame size (version 1, Micro-GPS) still names the file:
  // too small for SIFT.
  MapDatabase db = ReadMapDatabase(Db());
  db.frame_width = db.frame_height = 0;
  const Localizer localizer(db, LocateOptions());
  try {
    localizer.LocateImage(D("tiny.png"), nullptr);
    ADD_FAILURE() << "a 1x1 query was accepted";
  } catch (const QueryImageError& e) {
    EXPECT_EQ(e.path(), D("tiny.png"));
    EXPECT_NE(std::string(e.what()).find("1x1 px, too small for SIFT"), std::string::npos) << e.what();
  }
  // The features stage names it too (its camera's size is another check, after this one).
  EXPECT_THROW(ExtractFrameFeatures(D("tiny.png"), ReadCapture(D("db")).info.camera, SiftOptions()), FileError);
}

TEST_F(Batch, DevicesAsInputsEndWithAnError) {
  // --db /dev/zero reads its 32-byte header and stops: wrong magic, exit 1, no results.
  const RunResult z = RunMgps("locate --db /dev/zero --image " + D("test/frames/frame000000.png") + " --out " + D("z.csv"));
  EXPECT_EQ(z.exit_code, 1) << z.output;
  EXPECT_NE(z.output.find("/dev/zero: not a MGPSMPDB file"), std::string::npos) << z.output;
  EXPECT_FALSE(fs::exists(D("z.csv")));
  const RunResult b = RunMgps("build-db --capture " + D("db") + " --work " + D("work") + " --poses truth --basis /dev/zero"
                              " --out " + D("z.mgpsdb"));
  EXPECT_EQ(b.exit_code, 1) << b.output;
  EXPECT_NE(b.output.find("/dev/zero: not a MGPSPCAB file"), std::string::npos) << b.output;
}

TEST_F(Batch, BuildDbIsByteIdenticalInTwoFoldersWithOneAndTwoThreads) {
  // The same capture copied to two folders of different depth; features, build-db (from the
  // truth and from a poses.csv of the work folder) and locate with 1 thread in one, 2 in the
  // other: identical .feat files, databases and results.
  const fs::path a = *dir_ / "copy_a", b = *dir_ / "deeper" / "copy_b";
  for (const fs::path& root : {a, b}) {
    fs::create_directories(root);
    fs::copy(D("db"), root / "db", fs::copy_options::recursive);
    fs::copy(D("test"), root / "test", fs::copy_options::recursive);
  }
  const Capture capture = ReadCapture(D("db"));
  std::vector<FramePose> poses;
  for (const FrameRecord& f : capture.frames) {
    FramePose p;
    p.index = f.index;
    p.map_from_frame = Rigid2(f.truth_map_from_frame.theta + 0.001, f.truth_map_from_frame.t + Eigen::Vector2d(3, -2));
    poses.push_back(p);
  }
  std::map<std::string, std::string> bytes[2];
  for (int k = 0; k < 2; ++k) {
    const fs::path root = k == 0 ? a : b;
    const int threads = k + 1;
    const std::string cap = (root / "db").string(), work = (root / "work").string();
    FeatureStageOptions f;
    f.threads = threads;
    RunFeatureStage(::mgps::testing::InFolders(f, cap, work));
    for (const auto& e : fs::directory_iterator(root / "work" / "features"))
      if (e.path().extension() == ".feat" || e.path().filename() == "settings.txt")
        bytes[k]["features/" + e.path().filename().string()] = ReadFileBytes(e.path().string());
    WritePoseTable((root / "work" / "poses.csv").string(), poses);
    for (const std::string source : {"truth", ""}) {
      BuildDbStageOptions o;
      o.capture = cap;
      o.work = work;
      o.poses = source;
      o.out = (root / ("map_" + std::string(source.empty() ? "mapped" : source) + ".mgpsdb")).string();
      o.db.threads = threads;
      RunBuildDbStage(o);  // with the repeat check (it localizes every map image)
      bytes[k][fs::path(o.out).filename().string()] = ReadFileBytes(o.out);
    }
    // From the Micro-GPS layout as well (its images are extracted here, not reused).
    const RunResult e = RunMgps("export-microgps --quiet --capture " + cap + " --out " + (root / "mg").string());
    ASSERT_EQ(e.exit_code, 0) << e.output;
    const RunResult m = RunMgps("build-db --quiet --threads " + std::to_string(threads) + " --no-check-repeats --microgps " +
                                (root / "mg").string() + " --out " + (root / "mg.mgpsdb").string());
    ASSERT_EQ(m.exit_code, 0) << m.output;
    bytes[k]["mg.mgpsdb"] = ReadFileBytes((root / "mg.mgpsdb").string());
    // locate, twice here, with this thread count.
    for (int run = 0; run < 2; ++run) {
      LocateStageOptions l;
      l.db = (root / "map_truth.mgpsdb").string();
      l.capture = (root / "test").string();
      l.threads = threads;
      l.out = (root / ("results" + std::to_string(run) + ".csv")).string();
      RunLocateStage(l);
      // Every column but the timings.
      std::string rows;
      for (const auto& [image, cells] : Rows(l.out))
        for (const auto& [column, cell] : cells)
          if (column.rfind("t_", 0) != 0) rows += image + "|" + column + "=" + cell + "\n";
      bytes[k]["results" + std::to_string(run)] = rows;
    }
  }
  ASSERT_EQ(bytes[0].size(), bytes[1].size());
  EXPECT_GT(bytes[0].size(), 8u);
  for (const auto& [name, content] : bytes[0]) {
    ASSERT_TRUE(bytes[1].count(name)) << name;
    EXPECT_TRUE(content == bytes[1].at(name)) << name << " differs between the folders / thread counts";
    EXPECT_FALSE(content.empty()) << name;
  }
  EXPECT_EQ(bytes[0].at("results0"), bytes[0].at("results1"));
  // Nothing of the folders is recorded.
  for (const auto& [name, content] : bytes[1]) EXPECT_EQ(content.find("copy_b"), std::string::npos) << name;
  EXPECT_NE(bytes[0].at("results0").find("localized=1"), std::string::npos);
}

}  // namespace
}  // namespace mgps
