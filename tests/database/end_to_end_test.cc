// End to end on a small synthetic case: synth -> build-db from ground-truth poses -> locate a
// test session (success floor, no wrong "localized" verdict), the pca stage, and bad input
// through the mgps program: a blank query, a query off the map, a map without poses.
#include <array>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>

#include <unistd.h>

#include <gtest/gtest.h>

#include "core/binary_io.h"
#include "core/error.h"
#include "core/image_io.h"
#include "database/pca.h"
#include "database/stages.h"
#include "datasets/microgps.h"
#include "datasets/pose_table.h"
#include "simulation/synth.h"
#include "datasets/work_dir.h"
#include "tests/database/small_map.h"
#include "tests/test_util.h"
#include "core/pose_error.h"
#include "tests/synth_scene.h"

namespace mgps {
namespace {
namespace fs = std::filesystem;

using ::mgps::testing::RunMgps;
using ::mgps::testing::RunResult;

// Small frames (320 x 256 at the paper's 0.16 mm/px) keep the whole suite well under a minute.
SynthOptions SmallOptions() { return ::mgps::testing::SmallMapOptions("asphalt", 0.16, 3, 16); }

// One capture pair for the whole suite.
class EndToEnd : public ::mgps::testing::SmallMapSuite<EndToEnd> {
 public:
  static SynthOptions MapOptions() { return SmallOptions(); }
  static constexpr bool kCheckRepeats = true;
  static constexpr const char* kName = "database_e2e";
};

TEST_F(EndToEnd, SiftSettingsComeFromTheDatabase) {
  // locate refuses SIFT flags that differ from the map's, and takes the map's otherwise.
  LocateStageOptions o;
  o.db = D("work/map.mgpsdb");
  o.image = D("test/frames/frame000000.png");
  o.out = D("one.csv");
  o.locate.sift.contrast_threshold = 0.02;
  o.sift_given = true;
  try {
    RunLocateStage(o);
    ADD_FAILURE() << "conflicting SIFT flags were accepted";
  } catch (const UsageError& e) {
    EXPECT_NE(std::string(e.what()).find("contrast-threshold 0.02"), std::string::npos) << e.what();
  }
  o.sift_given = false;  // the same options, not given as flags: the database's settings win
  EXPECT_EQ(RunLocateStage(o).queries, 1u);
  o.locate.sift = SiftOptions();
  o.sift_given = true;  // given, but equal to the database's
  EXPECT_EQ(RunLocateStage(o).queries, 1u);
  // build-db refuses .feat files made with other settings than its own.
  BuildDbStageOptions b;
  b.capture = D("db");
  b.work = D("work");
  b.poses = "truth";
  b.out = D("other.mgpsdb");
  b.db.sift.contrast_threshold = 0.03;
  EXPECT_THROW(RunBuildDbStage(b), UsageError);
  EXPECT_FALSE(fs::exists(b.out));
}

TEST_F(EndToEnd, BuildDbRefusesAFeatFileOfOtherSiftSettings) {
  // settings.txt matches build-db's settings, but one .feat was made with others (a mixed set,
  // e.g. left by an interrupted features run): build-db names that file and writes nothing.
  const fs::path work = *dir_ / "mixed-work";
  fs::remove_all(work);
  fs::create_directories(work);
  fs::copy(D("work/features"), work / "features");
  const Capture capture = ReadCapture(D("db"));
  const std::string feat = WorkDir(work.string()).Features(capture.frames[3]);
  SiftOptions other;
  other.contrast_threshold = 0.03;
  WriteFeatures(feat, ReadFeatures(feat), FeatureSettingsTag(FeatureSettingsText(other, capture.info.camera)));
  BuildDbStageOptions b;
  b.capture = D("db");
  b.work = work.string();
  b.poses = "truth";
  b.out = (work / "map.mgpsdb").string();
  b.check_repeats = false;
  try {
    RunBuildDbStage(b);
    ADD_FAILURE() << "a .feat of other SIFT settings was accepted";
  } catch (const FileError& e) {
    EXPECT_NE(std::string(e.what()).find(feat), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("other SIFT settings"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(b.out));
  fs::remove_all(work);
}

TEST_F(EndToEnd, LocateRefusesAContrastThresholdFlagOtherThanTheDatabases) {
  // The map was built with the default contrast threshold (0.04): the flag is refused, exit 2,
  // with both settings named and no results written.
  const std::string out = D("refused.csv");
  const RunResult r = RunMgps("locate --db " + D("work/map.mgpsdb") + " --capture " + D("test") + " --out " + out +
                              " --contrast-threshold 0.02");
  EXPECT_EQ(r.exit_code, 2) << r.output;
  EXPECT_NE(r.output.find("contrast-threshold 0.02"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("contrast-threshold 0.04"), std::string::npos) << r.output;
  EXPECT_FALSE(fs::exists(out));
  // The database's own value is no conflict.
  const RunResult same = RunMgps("locate --db " + D("work/map.mgpsdb") + " --image " +
                                 D("test/frames/frame000000.png") + " --out " + out + " --contrast-threshold 0.04");
  EXPECT_EQ(same.exit_code, 0) << same.output;
}

TEST_F(EndToEnd, TheFastProfileLocatesFromTheSameWorkFolder) {
  // A database with other SIFT settings than the mapping's features, extracted by build-db
  // itself, and the bounded search: the queries are extracted as the database records. Two
  // profiles: OpenCV's SIFT with no upsampled octave at the frame's half resolution (downscale
  // 0.25), and mgps's own scale space at 0.5 with no upsampled octave (first_octave 0); both
  // keep the strongest keypoints spread over the frame.
  for (const int own : {0, 1}) {
    const std::string name = own ? "own" : "fast";
    BuildDbStageOptions b;
    b.capture = D("db");
    b.work = D("work");
    b.poses = "truth";
    b.out = D(name + ".mgpsdb");
    b.reuse_features = false;
    b.db.threads = 2;
    b.db.sift.downscale = own ? 0.5 : 0.25;
    b.db.sift.first_octave = own ? 0 : -1;
    b.db.sift.max_features = 150;
    b.db.sift.keypoint_grid = 4;
    b.repeats.locate.search.kdtree_leaf_size = 32;
    b.repeats.locate.search.leaves = 32;
    const BuildDbStageSummary bs = RunBuildDbStage(b);
    EXPECT_EQ(bs.reused_feature_files, 0u);
    const MapDatabase db = ReadMapDatabase(b.out);
    ASSERT_TRUE(db.sift.has_value());
    EXPECT_EQ(db.sift->keypoint_grid, 4);
    EXPECT_EQ(db.sift->first_octave, own ? 0 : -1);
    LocateStageOptions o;
    o.db = b.out;
    o.capture = D("test");
    o.out = D(name + ".csv");
    o.threads = 2;
    o.locate.search.kdtree_leaf_size = 32;
    o.locate.search.leaves = 32;
    const LocateStageSummary s = RunLocateStage(o);
    ASSERT_EQ(s.queries, 16u) << name;
    EXPECT_GE(s.correct, 12u) << name;
    EXPECT_EQ(s.wrong_localized, 0u) << name;
  }
}

TEST_F(EndToEnd, LocatesTheTestSessionWithoutWrongVerdicts) {
  LocateStageOptions o;
  o.db = D("work/map.mgpsdb");
  o.capture = D("test");
  o.out = D("results.csv");
  o.threads = 2;
  const LocateStageSummary s = RunLocateStage(o);
  ASSERT_EQ(s.queries, 16u);
  ASSERT_TRUE(s.has_truth);
  // Chance is ~0: a pose within 30 px and 1.5 deg anywhere on the map.
  EXPECT_GE(s.correct, 13u);
  EXPECT_EQ(s.wrong_localized, 0u);
  EXPECT_LT(s.median_error_px, 1.5);
  std::ifstream in(o.out);
  std::string header;
  std::getline(in, header);
  for (const char* col : {"image", "localized", "x_px", "y_px", "theta", "x_mm", "peak_votes", "second_peak_votes",
                          "inliers", "confidence", "t_features_ms", "t_search_ms", "t_ransac_ms", "t_total_ms"})
    EXPECT_NE(header.find(col), std::string::npos) << col;
  std::string row;
  std::getline(in, row);
  EXPECT_EQ(row.rfind("frames/", 0), 0u) << row;  // the image path as given

  // A geo-anchored copy of the map reports WGS84 positions and headings.
  MapDatabase geo_db = ReadMapDatabase(o.db);
  geo_db.geo_anchor = GeoAnchor{40.3461, -74.6551, 20.0, 30.0};
  WriteMapDatabase(D("geo.mgpsdb"), geo_db);
  o.db = D("geo.mgpsdb");
  o.out = D("geo.csv");
  RunLocateStage(o);
  {
    std::ifstream g(o.out);
    std::string line;
    std::getline(g, line);
    std::map<std::string, size_t> column;
    {
      std::stringstream ss(line);
      for (std::string c; std::getline(ss, c, ',');) column[c] = column.size();
    }
    ASSERT_TRUE(column.count("lat") && column.count("lon") && column.count("heading_deg"));
    bool checked = false;
    while (std::getline(g, line) && !checked) {
      std::vector<std::string> cells;
      std::stringstream ss(line);
      for (std::string c; std::getline(ss, c, ',');) cells.push_back(c);
      if (cells[1] != "1") continue;
      // Within a metre of the anchor (the map is 16 cm across).
      EXPECT_NEAR(std::stod(cells[column["lat"]]), 40.3461, 1e-5);
      EXPECT_NEAR(std::stod(cells[column["lon"]]), -74.6551, 1e-5);
      const double heading = std::stod(cells[column["heading_deg"]]);
      EXPECT_GE(heading, 0.0);
      EXPECT_LT(heading, 360.0);
      checked = true;
    }
    EXPECT_TRUE(checked);
  }
  o.db = D("work/map.mgpsdb");

  // The pca stage, then a compact (uint8, 8-dim) database with that basis.
  PcaStageOptions p;
  p.captures = {D("db")};
  p.frames_per_capture = 6;
  p.components = 16;
  p.threads = 2;
  const PcaStageSummary ps = RunPcaStage(p);
  const PcaBasis& basis = ps.basis;
  EXPECT_EQ(basis.max_dims(), 16);
  EXPECT_GT(ps.variance_16, ps.variance_8);
  WritePcaBasis(D("own.pca"), basis);
  BuildDbStageOptions b;
  b.capture = D("db");
  b.work = D("work");
  b.poses = "truth";
  b.basis = D("own.pca");
  b.out = D("u8.mgpsdb");
  b.db.encoding = "uint8";
  b.db.dims = 8;
  const BuildDbStageSummary bs = RunBuildDbStage(b);
  EXPECT_EQ(bs.reused_feature_files, bs.images);
  EXPECT_LT(bs.file_bytes, fs::file_size(D("work/map.mgpsdb")));
  // The byte budget holds: 4 KiB of features per image, and little besides (the image's pose
  // and path; the header and basis are shared by the map).
  const MapDatabase u8 = ReadMapDatabase(b.out);
  const size_t shared = 2 * 1024 + 128 * 4 * (1 + 8);
  EXPECT_LE(bs.file_bytes, shared + u8.images.size() * (4096 + 64)) << bs.file_bytes << " bytes for " << u8.images.size();
  o.db = b.out;
  o.out = D("u8.csv");
  const LocateStageSummary u = RunLocateStage(o);
  EXPECT_EQ(u.wrong_localized, 0u);
  EXPECT_GE(u.correct, 8u);
}

TEST_F(EndToEnd, MicroGpsLayoutThroughTheProgram) {
  ExportMicroGpsOptions e;
  e.capture = D("db");
  e.test_capture = D("test");
  e.out = D("microgps");
  ExportMicroGps(e);
  const RunResult b = RunMgps("build-db --quiet --microgps " + D("microgps") + " --dims 16 --out " + D("mg.mgpsdb"));
  ASSERT_EQ(b.exit_code, 0) << b.output;
  std::string list;
  for (const auto& entry : fs::directory_iterator(D("microgps")))
    if (entry.path().extension() == ".test") list = entry.path().string();
  ASSERT_FALSE(list.empty());
  const RunResult l = RunMgps("locate --db " + D("mg.mgpsdb") + " --list " + list + " --out " + D("mg.csv"));
  ASSERT_EQ(l.exit_code, 0) << l.output;
  // The Micro-GPS layout has no camera model: frames are used as they are (with the synthetic
  // lens distortion), so only a loose floor; poses are checked against the capture's truth.
  const Capture test = ReadCapture(D("test"));
  std::ifstream in(D("mg.csv"));
  std::string line;
  std::getline(in, line);
  int localized = 0, rows = 0;
  while (std::getline(in, line)) {
    std::stringstream ss(line);
    std::string image, flag, x, y, theta;
    std::getline(ss, image, ',');
    std::getline(ss, flag, ',');
    std::getline(ss, x, ',');
    std::getline(ss, y, ',');
    std::getline(ss, theta, ',');
    const FrameRecord& f = test.frames[rows++];
    if (flag != "1") continue;
    ++localized;
    const PoseError e = ComputePoseError(Rigid2(std::stod(theta), std::stod(x), std::stod(y)), f.TruthSimilarity(),
                                         FrameCentre(320, 256));
    EXPECT_LT(e.px, 30.0) << image;
  }
  EXPECT_EQ(rows, 16);
  EXPECT_GE(localized, 8) << l.output;
}

TEST_F(EndToEnd, BadInputIsNotLocalizedAndNamed) {
  // A blank (textureless) frame.
  WriteImage(D("blank.png"), cv::Mat(256, 320, CV_8U, cv::Scalar(128)));
  // A frame of other ground (another seed): off the map.
  SynthOptions other = SmallOptions();
  other.seed = 99;
  const SynthGround ground(other, false);
  const std::vector<PlannedFrame> plan = PlanSession(other);
  WriteImage(D("offmap.png"), RenderFrame(ground, SynthCamera(other), other, false, plan[plan.size() / 2], 5));
  std::ofstream(D("queries.test")) << "blank.png\noffmap.png\n";
  const RunResult r = RunMgps("locate --quiet --db " + D("work/map.mgpsdb") + " --list " + D("queries.test") +
                              " --out " + D("bad.csv"));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  std::ifstream in(D("bad.csv"));
  std::string line;
  std::getline(in, line);
  int rows = 0;
  while (std::getline(in, line)) {
    ++rows;
    EXPECT_NE(line.find(",0,,,,"), std::string::npos) << "a pose was printed: " << line;
  }
  EXPECT_EQ(rows, 2);
  // Single image mode, heat map for the debug dir.
  const RunResult s = RunMgps("locate --quiet --db " + D("work/map.mgpsdb") + " --image " + D("test/frames/frame000003.png") +
                              " --debug-dir " + D("debug") + " --out " + D("one.csv"));
  EXPECT_EQ(s.exit_code, 0) << s.output;
  EXPECT_TRUE(fs::exists(D("debug/frame000003_votes.png")));

  // Clear messages: a map without poses, a foreign database or basis file, no queries.
  const RunResult m = RunMgps("build-db --capture " + D("db") + " --work " + D("work2"));
  EXPECT_NE(m.exit_code, 0);
  EXPECT_NE(m.output.find("poses.csv"), std::string::npos) << m.output;
  EXPECT_NE(m.output.find("--poses truth"), std::string::npos) << m.output;
  std::ofstream(D("junk.mgpsdb")) << "not a database";
  const RunResult l = RunMgps("locate --db " + D("junk.mgpsdb") + " --capture " + D("test"));
  EXPECT_NE(l.exit_code, 0);
  EXPECT_NE(l.output.find("junk.mgpsdb"), std::string::npos) << l.output;
  const RunResult b = RunMgps("build-db --capture " + D("db") + " --work " + D("work") + " --poses truth --basis " +
                              D("junk.mgpsdb") + " --out " + D("x.mgpsdb"));
  EXPECT_NE(b.exit_code, 0);
  EXPECT_NE(b.output.find("junk.mgpsdb"), std::string::npos) << b.output;
  EXPECT_NE(RunMgps("locate --db " + D("work/map.mgpsdb")).exit_code, 0);  // no queries
}

TEST_F(EndToEnd, AnOutputThatIsAnInputIsRefused) {
  const std::string db = D("work/map.mgpsdb");
  const std::string db_bytes = ReadFileBytes(db);
  fs::create_symlink(db, D("alias.mgpsdb"));
  const std::string image = D("test/frames/frame000000.png");
  const std::string image_bytes = ReadFileBytes(image);
  const std::string frames_bytes = ReadFileBytes(D("test/frames.csv"));
  // locate --out the database (spelled three ways), the query image, the capture's frames.csv.
  for (const std::string& args :
       {"--db " + db + " --capture " + D("test") + " --out " + db,
        "--db " + db + " --capture " + D("test") + " --out " + D("work/../work/./map.mgpsdb"),
        "--db " + D("alias.mgpsdb") + " --capture " + D("test") + " --out " + db,
        "--db " + db + " --capture " + D("test") + " --out " + D("alias.mgpsdb"),
        "--db " + db + " --image " + image + " --out " + image,
        "--db " + db + " --capture " + D("test") + " --out " + D("test/frames.csv")}) {
    const RunResult r = RunMgps("locate --quiet " + args);
    EXPECT_EQ(r.exit_code, 2) << args << "\n" << r.output;
    EXPECT_NE(r.output.find("is also an input"), std::string::npos) << r.output;
  }
  EXPECT_EQ(ReadFileBytes(db), db_bytes);
  EXPECT_TRUE(fs::is_symlink(fs::symlink_status(D("alias.mgpsdb"))));
  EXPECT_EQ(ReadFileBytes(image), image_bytes);
  EXPECT_EQ(ReadFileBytes(D("test/frames.csv")), frames_bytes);

  // build-db --poses P --out P: a real poses table, refused before any work.
  const std::string table = D("poses.csv");
  WritePoseTable(table, ::mgps::testing::TruthPoseTable(ReadCapture(D("db"))));
  const std::string table_bytes = ReadFileBytes(table);
  const std::string io = "build-db --quiet --capture " + D("db") + " --work " + D("work") + " --poses " + table;
  for (const std::string& out : {table, D("./poses.csv"), D("work/../poses.csv")}) {
    const RunResult r = RunMgps(io + " --out " + out);
    EXPECT_EQ(r.exit_code, 2) << r.output;
    EXPECT_NE(r.output.find(out), std::string::npos) << r.output;
    EXPECT_NE(r.output.find(table), std::string::npos) << r.output;
  }
  EXPECT_EQ(ReadFileBytes(table), table_bytes);
  // The same command with another output works (the check refuses only the clash).
  const RunResult ok = RunMgps(io + " --no-check-repeats --out " + D("from_table.mgpsdb"));
  EXPECT_EQ(ok.exit_code, 0) << ok.output;
  EXPECT_NO_THROW(ReadFileBytes(D("from_table.mgpsdb")));
  // Writing results to /dev/null leaves it a device (checked first through the library, so that
  // a regression does not replace /dev/null when the tests run as root).
  {
    AtomicFile probe("/dev/null");
    ASSERT_TRUE(probe.in_place());
  }
  const RunResult null = RunMgps("locate --quiet --db " + db + " --image " + image + " --out /dev/null");
  EXPECT_EQ(null.exit_code, 0) << null.output;
  EXPECT_TRUE(fs::is_character_file(fs::symlink_status("/dev/null")));
}

TEST(CommandLine, IntegersThatWouldWrapAreRefused) {
  for (const std::string flag : {"--dims 4294967312", "--dims 12abc", "--threads 4294967297", "--seed -1"}) {
    const RunResult r = RunMgps("build-db --capture nowhere --work nowhere " + flag);
    EXPECT_EQ(r.exit_code, 2) << flag << ": " << r.output;
    EXPECT_NE(r.output.find(flag.substr(0, flag.find(' '))), std::string::npos) << r.output;
    EXPECT_NE(r.output.find(flag.substr(flag.find(' ') + 1)), std::string::npos) << r.output;
    EXPECT_EQ(r.output.find("nowhere"), std::string::npos) << "parsed past the flag: " << r.output;
  }
  // The help states the range the check applies.
  const RunResult help = RunMgps("build-db --help");
  EXPECT_NE(help.output.find("--dims VALUE"), std::string::npos);
  EXPECT_NE(help.output.find("1 to 128"), std::string::npos) << help.output;
}

}  // namespace
}  // namespace mgps
